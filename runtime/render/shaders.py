"""GLSL sources (OpenGL 3.3 core), one program per kind of thing drawn.

- ``MESH``: instanced capsules and spheres, ray-cast: each instance (end points ``a``, ``b``
  and a radius; ``a == b`` is a sphere) draws the back faces of the box that bounds it (12
  triangles, whatever the size on screen), and the fragment shader intersects the eye ray through
  the pixel with the exact capsule, discards misses and writes the hit's depth and normal. So silhouettes are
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

Shading keeps a colour's hue: the lit colour is the base colour times one scalar in [0.25, 1], so
a pixel test can tell the fighter's colour from the background and from the other markers.
"""

MESH_VERTEX = """
#version 330
uniform mat4 u_view_projection;
in vec3 in_corner;
in vec3 in_a;
in vec3 in_b;
in float in_radius;
in vec3 in_colour;
flat out vec3 v_a;
flat out vec3 v_b;
flat out float v_radius;
flat out vec3 v_colour;
void main() {
    vec3 axis = in_b - in_a;
    float len = length(axis);
    vec3 y = len > 1e-6 ? axis / len : vec3(0.0, 1.0, 0.0);
    vec3 helper = abs(y.y) < 0.99 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
    vec3 x = normalize(cross(y, helper));
    vec3 z = cross(x, y);
    // the box that bounds the capsule, a little larger so its faces never graze the surface
    float r = in_radius * 1.02;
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
uniform vec3 u_light;
uniform vec3 u_eye;
uniform mat3 u_colour_matrix;
flat in vec3 v_a;
flat in vec3 v_b;
flat in float v_radius;
flat in vec3 v_colour;
out vec4 f_colour;

void main() {
    // the eye ray through this pixel, from the pixel's place in its viewport: the same numbers
    // wherever the viewport sits, so a side-by-side half is the mono image exactly
    vec2 ndc = (gl_FragCoord.xy - u_viewport.xy) / u_viewport.zw * 2.0 - 1.0;
    vec4 far = u_inverse_view_projection * vec4(ndc, 1.0, 1.0);
    vec3 rd = normalize(far.xyz / far.w - u_eye);
    // nearest hit of the ray u_eye + t rd with the capsule v_a..v_b (I. Quilez's formulation):
    // the cylinder's side if the hit lies between the ends, else the sphere of the nearer end
    vec3 ba = v_b - v_a;
    vec3 oa = u_eye - v_a;
    float r2 = v_radius * v_radius;
    float baba = dot(ba, ba);
    float bard = dot(ba, rd);
    float baoa = dot(ba, oa);
    float a = baba - bard * bard;
    float b = baba * dot(rd, oa) - baoa * bard;
    float c = baba * dot(oa, oa) - baoa * baoa - r2 * baba;
    float h = b * b - a * c;
    float t_side = (-b - sqrt(max(h, 0.0))) / max(a, 1e-12);
    float y = baoa + t_side * bard;
    bool side = h >= 0.0 && a > 1e-12 && y > 0.0 && y < baba;
    vec3 oc = y <= 0.0 ? oa : u_eye - v_b;     // a sphere (a == b) always takes this, with y = 0
    float bc = dot(rd, oc);
    float hc = bc * bc - (dot(oc, oc) - r2);
    float t = side ? t_side : -bc - sqrt(max(hc, 0.0));
    if ((!side && hc < 0.0) || t <= 0.0) discard;
    vec3 p = u_eye + t * rd;
    float along = clamp(dot(p - v_a, ba) / max(baba, 1e-12), 0.0, 1.0);
    vec3 n = (p - (v_a + along * ba)) / v_radius;
    float z = dot(u_view_z, vec4(p, 1.0));
    gl_FragDepth = clamp(0.5 - 0.5 * (u_depth.x + u_depth.y / z), 0.0, 1.0);
    float key = max(dot(n, u_light), 0.0);
    float head = max(-dot(n, rd), 0.0);
    f_colour = vec4(u_colour_matrix * (v_colour * (0.25 + 0.40 * key + 0.35 * head)), 1.0);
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
