"""What the robot sees: point-cloud sources (cameras, the scene's geometry, files),
the self-filter and work volume, cloud files, and the items' poses fitted and
tracked from the cameras' points."""
