"""Meshcat drawings of the controller (trajectory, virtual tools, allowable
surface) and of the point cloud, and the plots of an evaluation campaign."""
