world: {width: 10, height: 10}
robot:
  - state: [1, 1, 0]
    goal: [9, 9, 0]
obstacle:
  - shape: {name: 'polygn', vertices: [[1, 1], [2, 1], [2, 2]]}
