world: {width: 10, height: 10}
robot:
  - number: 3
    distribution: {name: 'randon'}
