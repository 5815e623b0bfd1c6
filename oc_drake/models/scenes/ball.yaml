# A ball on the floor to the robot's front left, the robot turned towards it.
name: ball
robot:
  position: [0.0, 0.0]
  yaw: 0.3
  nominal_pose: home
objects:
  - name: ball
    kind: ball
    size: [0.11]
    mass: 0.45
    pose: {position: [0.9, 0.4, 0.11]}
    color: [0.9, 0.9, 0.9, 1.0]
