"""Shapes and what is computed from them alone: the items' primitives and their
allowable grasp surfaces, rotations, signed distances and surface samples, what
rests on what in a pile, and the compiled-kernel decorator these share."""
