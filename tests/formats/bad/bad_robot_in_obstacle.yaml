world: {width: 10, height: 10}
robot:
  - kinematics: {name: 'omni'}
    state: [5, 5.5, 0]
    goal: [9, 9, 0]
obstacle:
  - shape: {name: 'circle', radius: 1.0}
    state: [5, 5, 0]
