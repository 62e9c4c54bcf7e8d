"""GLSL sources (OpenGL 3.3 core), one program per kind of thing drawn.

- ``MESH``: instanced round cones (capsules, spheres), ray-cast: each instance (end points
  ``a``, ``b`` and a radius at each; equal radii a capsule, ``a == b`` a sphere) draws the back faces of the box that bounds it (12
  triangles, whatever the size on screen), and the fragment shader intersects the eye ray through
  the pixel with the exact round cone, discards misses and writes the hit's depth and normal. So silhouettes are
  exact at any resolution and the vertex work, which bounds llvmpipe, stays tiny. The eye is the
  projection centre of every view (the off-axis wall eye or the operator camera). The shader is
  straight-line code (llvmpipe executes both sides of a branch under a mask) and gets the depth
  from the view matrix's third row and two projection entries, which holds for every projection
  here (``vrfighter.rig.projection.off_axis`` and ``views.perspective`` share that third row form).
- ``LINES``: coloured lines in the room frame (floor grid, screen outlines).
- Both end with ``u_colour_matrix`` (identity, or an anaglyph eye's matrix) applied to the colour.
- ``ANAGLYPH``: a full-screen triangle mixing two eye textures through Dubois' matrices (the
  exact, slower anaglyph: texture fetches are expensive on llvmpipe).
- ``TEXT``: instanced glyph quads in pixel coordinates, sampled from a glyph atlas.

Shading keeps a colour's hue: the lit colour is the base colour times one scalar in [0.16, 1] (a
white key light, a white fill light from the other side, sky and rim terms), so
a pixel test can tell the fighter's colour from the background and from the other markers.
"""

MESH_VERTEX = """
#version 330
uniform mat4 u_view_projection;
in vec3 in_corner;
in vec3 in_a;
in vec3 in_b;
in vec2 in_radius;          // at a, at b (a round cone; equal: a capsule; a == b: a sphere)
in vec3 in_colour;
flat out vec3 v_a;
flat out vec3 v_b;
flat out vec2 v_radius;
flat out vec3 v_colour;
void main() {
    vec3 axis = in_b - in_a;
    float len = length(axis);
    vec3 y = len > 1e-6 ? axis / len : vec3(0.0, 1.0, 0.0);
    vec3 helper = abs(y.y) < 0.99 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
    vec3 x = normalize(cross(y, helper));
    vec3 z = cross(x, y);
    // the box that bounds the round cone, a little larger so its faces never graze the surface
    float r = max(in_radius.x, in_radius.y) * 1.02;
    vec3 world = 0.5 * (in_a + in_b) + x * (in_corner.x * r) + y * (in_corner.y * (0.5 * len + r))
                 + z * (in_corner.z * r);
    v_a = in_a;
    v_b = in_b;
    v_radius = in_radius;
    v_colour = in_colour;
    gl_Position = u_view_projection * vec4(world, 1.0);
}
"""

MESH_FRAGMENT = """
#version 330
uniform mat4 u_inverse_view_projection;
uniform vec4 u_viewport;    // x, y, width, height of the eye's viewport, pixels
uniform vec4 u_view_z;      // third row of the view matrix: eye-space z of a room point
uniform vec2 u_depth;       // projection[2][2], projection[2][3]
uniform vec3 u_light;       // key light, towards the light
uniform vec3 u_fill;        // fill light, towards the light
uniform vec3 u_eye;
uniform mat3 u_colour_matrix;
flat in vec3 v_a;
flat in vec3 v_b;
flat in vec2 v_radius;
flat in vec3 v_colour;
out vec4 f_colour;

void main() {
    // the eye ray through this pixel, from the pixel's place in its viewport: the same numbers
    // wherever the viewport sits, so a side-by-side half is the mono image exactly
    vec2 ndc = (gl_FragCoord.xy - u_viewport.xy) / u_viewport.zw * 2.0 - 1.0;
    vec4 far = u_inverse_view_projection * vec4(ndc, 1.0, 1.0);
    vec3 rd = normalize(far.xyz / far.w - u_eye);
    // nearest hit of the ray u_eye + t rd with the round cone (I. Quilez's formulation): the
    // cone's side if the hit lies between the tangent circles, else the nearer end sphere
    float ra = v_radius.x;
    float rb = v_radius.y;
    vec3 ba = v_b - v_a;
    vec3 oa = u_eye - v_a;
    vec3 ob = u_eye - v_b;
    float rr = ra - rb;
    float m0 = dot(ba, ba);
    float m1 = dot(ba, oa);
    float m2 = dot(ba, rd);
    float m3 = dot(rd, oa);
    float m5 = dot(oa, oa);
    float m6 = dot(ob, rd);
    float m7 = dot(ob, ob);
    float d2 = m0 - rr * rr;
    float k2 = d2 - m2 * m2;
    float k1 = d2 * m3 - m1 * m2 + m2 * rr * ra;
    float k0 = d2 * m5 - m1 * m1 + m1 * rr * ra * 2.0 - m0 * ra * ra;
    float h = k1 * k1 - k0 * k2;
    float t_side = (-sqrt(max(h, 0.0)) - k1) / (abs(k2) > 1e-12 ? k2 : 1e-12);
    float y = m1 - ra * rr + t_side * m2;
    bool side = h >= 0.0 && d2 > 1e-12 && y > 0.0 && y < d2;
    float h1 = m3 * m3 - m5 + ra * ra;
    float h2 = m6 * m6 - m7 + rb * rb;
    float t1 = h1 >= 0.0 ? -m3 - sqrt(max(h1, 0.0)) : 1e20;
    float t2 = h2 >= 0.0 ? -m6 - sqrt(max(h2, 0.0)) : 1e20;
    float t_cap = min(t1, t2);
    float t = side ? t_side : t_cap;
    if (t <= 0.0 || t > 1e19) discard;
    vec3 p = u_eye + t * rd;
    vec3 n_side = normalize(d2 * (oa + t * rd) - ba * y);
    vec3 n = side ? n_side : (t1 <= t2 ? (p - v_a) / ra : (p - v_b) / rb);
    float z = dot(u_view_z, vec4(p, 1.0));
    gl_FragDepth = clamp(0.5 - 0.5 * (u_depth.x + u_depth.y / z), 0.0, 1.0);
    // white key and fill lights keep the hue: lit colour = base colour times one scalar
    float key = max(dot(n, u_light), 0.0);
    float fill = max(dot(n, u_fill), 0.0);
    float sky = 0.5 + 0.5 * n.y;
    float rim = pow(1.0 - max(-dot(n, rd), 0.0), 3.0);
    float light = min(0.16 + 0.10 * sky + 0.62 * key + 0.24 * fill + 0.18 * rim, 1.0);
    f_colour = vec4(u_colour_matrix * (v_colour * light), 1.0);
}
"""

LINES_VERTEX = """
#version 330
uniform mat4 u_view_projection;
in vec3 in_position;
in vec3 in_colour;
out vec3 v_colour;
void main() {
    v_colour = in_colour;
    gl_Position = u_view_projection * vec4(in_position, 1.0);
}
"""

LINES_FRAGMENT = """
#version 330
uniform mat3 u_colour_matrix;
in vec3 v_colour;
out vec4 f_colour;
void main() {
    f_colour = vec4(u_colour_matrix * v_colour, 1.0);
}
"""

ANAGLYPH_VERTEX = """
#version 330
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""

ANAGLYPH_FRAGMENT = """
#version 330
uniform sampler2D u_left;
uniform sampler2D u_right;
uniform mat3 u_left_matrix;
uniform mat3 u_right_matrix;
out vec4 f_colour;
void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec3 l = texelFetch(u_left, texel, 0).rgb;
    vec3 r = texelFetch(u_right, texel, 0).rgb;
    f_colour = vec4(clamp(u_left_matrix * l + u_right_matrix * r, 0.0, 1.0), 1.0);
}
"""

TEXT_VERTEX = """
#version 330
uniform vec2 u_viewport;
in vec2 in_corner;
in vec4 in_rect;
in vec4 in_uv;
in vec4 in_colour;
out vec2 v_uv;
out vec4 v_colour;
void main() {
    vec2 p = in_rect.xy + in_corner * in_rect.zw;
    v_uv = mix(in_uv.xy, in_uv.zw, in_corner);
    v_colour = in_colour;
    gl_Position = vec4(p.x / u_viewport.x * 2.0 - 1.0, 1.0 - p.y / u_viewport.y * 2.0, 0.0, 1.0);
}
"""

TEXT_FRAGMENT = """
#version 330
uniform sampler2D u_atlas;
in vec2 v_uv;
in vec4 v_colour;
out vec4 f_colour;
void main() {
    f_colour = vec4(v_colour.rgb, v_colour.a * texture(u_atlas, v_uv).r);
}
"""

# Soft floor shadows: one instanced quad per body part, on the floor under the part as the
# shadow light projects it (a near-vertical sky light), darkening by the distance to the part's
# projected segment. Cheap: the quads cover only the shadow, and the fragment work is a few flops.
SHADOW_VERTEX = """
#version 330
uniform mat4 u_view_projection;
in vec2 in_corner;          // (-1..1, -1..1)
in vec4 in_ends;            // projected a (x, z), b (x, z) on the floor
in vec3 in_shape;           // outer radius at a, at b, strength
out vec2 v_floor;
flat out vec4 v_ends;
flat out vec3 v_shape;
void main() {
    vec2 a = in_ends.xy;
    vec2 b = in_ends.zw;
    vec2 d = b - a;
    float len = length(d);
    vec2 u = len > 1e-6 ? d / len : vec2(1.0, 0.0);
    vec2 v = vec2(-u.y, u.x);
    float r = max(in_shape.x, in_shape.y);
    vec2 p = 0.5 * (a + b) + u * in_corner.x * (0.5 * len + r) + v * in_corner.y * r;
    v_floor = p;
    v_ends = in_ends;
    v_shape = in_shape;
    gl_Position = u_view_projection * vec4(p.x, 0.0, p.y, 1.0);
}
"""

SHADOW_FRAGMENT = """
#version 330
uniform mat3 u_colour_matrix;
in vec2 v_floor;
flat in vec4 v_ends;
flat in vec3 v_shape;
out vec4 f_colour;
void main() {
    vec2 a = v_ends.xy;
    vec2 ab = v_ends.zw - a;
    float s = clamp(dot(v_floor - a, ab) / max(dot(ab, ab), 1e-12), 0.0, 1.0);
    float r = mix(v_shape.x, v_shape.y, s);
    float d = length(v_floor - (a + s * ab)) / r;
    float alpha = v_shape.z * (1.0 - smoothstep(0.15, 1.0, d));
    f_colour = vec4(0.0, 0.0, 0.0, alpha);
}
"""
