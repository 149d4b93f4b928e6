world:
  width: 10
  height: [10
robot:
  - state: [1, 1, 0]
