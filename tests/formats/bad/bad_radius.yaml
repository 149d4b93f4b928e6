world: {width: 10, height: 10}
robot:
  - shape: {name: 'circle', radius: -1}
    state: [1, 1, 0]
    goal: [9, 9, 0]
