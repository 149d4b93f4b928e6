world: {width: 10, height: 10}
obstacle:
  - shape: {name: 'circle', radius: 1.0}
    state: [5, 5, 0]
