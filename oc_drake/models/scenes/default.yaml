# The default scene: the G1 at the origin facing +x, a box on the floor in front of it.
name: default
robot:
  position: [0.0, 0.0]
  yaw: 0.0
  nominal_pose: knees_bent
objects:
  - name: box
    kind: box
    size: [0.3, 0.3, 0.3]
    mass: 2.0
    friction: 0.8
    pose: {position: [0.8, 0.0, 0.15]}
    color: [0.8, 0.5, 0.2, 1.0]
floor:
  friction: 0.8
