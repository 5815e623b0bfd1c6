# A box resting on a 0.6 m table in front of the robot.
name: box_on_table
robot:
  position: [0.0, 0.0]
objects:
  - name: table
    kind: table
    size: [0.6, 0.8, 0.6]
    pose: {position: [0.9, 0.0, 0.3]}
  - name: box
    kind: box
    size: [0.3, 0.3, 0.3]
    mass: 2.0
    pose: {position: [0.8, 0.0, 0.75]}
