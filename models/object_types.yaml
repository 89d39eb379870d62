# The object catalog: every pickable type, described once. The shape is the type's
# shape primitive (its tag names it); sizes in m, mass in kg.
types:
  can:
    shape: !CylinderShape {diameter: 0.066, height: 0.12}
    mass: 0.35
    color: {rgba: [0.85, 0.85, 0.2, 1.0]}
    friction: 0.6
  parcel:
    shape: !BoxShape {size: [0.12, 0.08, 0.05]}
    mass: 0.25
    color: {rgba: [0.2, 0.5, 0.85, 1.0]}
    friction: 0.6
  ball:
    shape: !SphereShape {diameter: 0.07}
    mass: 0.15
    color: {rgba: [0.2, 0.75, 0.3, 1.0]}
    friction: 0.8
  envelope:
    shape: !EnvelopeShape {length: 0.22, width: 0.11, thickness: 0.01}
    mass: 0.08
    color: {rgba: [0.95, 0.93, 0.85, 1.0]}
    friction: 0.6
