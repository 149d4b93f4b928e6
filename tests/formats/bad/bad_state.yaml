world: {width: 10, height: 10}
robot:
  - number: 2
    state: [[1, 1, 0], [2, 'two', 0]]
    goal: [9, 9, 0]
