"""The reactive controller: the constraint-based task compiled once into a QP and
updated per tick, the distance field built from the cloud, the grasp choice and
reach check, and the LeafSystem that runs approach, contact, depart and homing."""
