# A suitcase (a large, low-friction box) standing on the floor, turned 30 degrees.
name: suitcase
robot:
  position: [0.0, 0.0]
objects:
  - name: suitcase
    kind: suitcase
    size: [0.25, 0.45, 0.65]
    mass: 6.0
    friction: 0.2
    pose: {position: [1.0, 0.3, 0.325], quaternion: [0.9659258, 0.0, 0.0, 0.2588190]}
    color: [0.2, 0.3, 0.7, 1.0]
