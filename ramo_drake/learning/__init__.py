"""Motions learned from demonstrations: recorded demonstrations, the PPCA motion
model fitted to them and conditioned on-line, and its plot."""
