world:
  width: 10
  width: 12
  height: 10
robot:
  - state: [1, 1, 0]
    goal: [9, 9, 0]
