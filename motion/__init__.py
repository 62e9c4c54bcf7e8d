"""The motion retrieval and adaptation core.

Owns skeletons and motions (the data model), the motion-capture readers and writers (BVH,
ASF/AMC), forward kinematics, the body map and morphology of a skeleton, and -- in later
modules -- the morphology-independent representation, retargeting, the strike database,
retrieval, IK and adaptation. Pure computation: imports numpy and scipy only, no sockets,
threads, windows or clocks.
"""
