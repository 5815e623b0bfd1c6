# The static props: a shelf with a box on it, a basket with a ball in it, a wall; two boxes on the floor.
name: props
robot:
  position: [-0.5, 0.0]
  joint_positions: {waist_yaw: 0.1}
objects:
  - name: shelf
    kind: shelf
    size: [0.8, 0.4, 0.7]
    pose: {position: [1.2, 1.0, 0.35]}
  - name: box_on_shelf
    kind: box
    size: [0.25, 0.25, 0.2]
    mass: 1.5
    pose: {position: [1.2, 1.0, 0.8]}
  - name: basket
    kind: basket
    size: [0.5, 0.5, 0.3]
    pose: {position: [1.2, -1.0, 0.15]}
  - name: ball
    kind: ball
    size: [0.1]
    mass: 0.4
    pose: {position: [1.2, -1.0, 0.12]}
  - name: wall
    kind: wall
    size: [0.1, 3.0, 1.0]
    pose: {position: [2.5, 0.0, 0.5]}
  - name: red_box
    kind: box
    size: [0.3, 0.3, 0.3]
    mass: 2.0
    pose: {position: [0.6, 0.5, 0.15]}
    color: [0.9, 0.1, 0.1, 1.0]
  - name: green_box
    kind: box
    size: [0.3, 0.3, 0.3]
    mass: 2.0
    pose: {position: [0.6, -0.5, 0.15], quaternion: [0.9238795, 0.0, 0.0, 0.3826834]}
    color: [0.1, 0.8, 0.1, 1.0]
