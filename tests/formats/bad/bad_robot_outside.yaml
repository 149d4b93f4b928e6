world: {width: 10, height: 10, offset: [0, 0]}
robot:
  - state: [1, 1, 0]
    goal: [9, 9, 0]
  - state: [12, 5, 0]
    goal: [9, 9, 0]
