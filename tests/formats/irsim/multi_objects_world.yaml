# IR-SIM's documented multi-object world (usage/06multi_objects_world): two robot groups,
# one manual and one random, and a manual group of ten circles whose states lie mostly
# outside the 10 x 10 world (eleven states for ten objects). Written for pfarena's tests
# from IR-SIM's YAML documentation.
world:
  height: 10
  width: 10
  step_time: 0.1
  sample_time: 0.1
  offset: [0, 0]
  collision_mode: 'stop'
  control_mode: 'auto'

robot:
  - number: 2
    distribution: {name: 'manual'}
    kinematics: {name: 'diff'}
    shape:
      - {name: 'circle', radius: 0.2}
    state:
      - [1, 1, 0]
      - [2, 1, 0]
    goal:
      - [9, 9, 0]
      - [9, 2, 0]
    behavior:
      - {name: 'dash'}
      - {name: 'dash'}
    color:
      - 'royalblue'
      - 'red'

  - number: 4
    distribution: {name: 'random'}
    kinematics: {name: 'diff'}
    shape:
      - {name: 'circle', radius: 0.2}
    behavior:
      - {name: 'dash'}
    color:
      - 'pink'

obstacle:
  - number: 10
    distribution: {name: 'manual'}
    state: [[4, 8], [31, 38], [10, 20], [41, 25], [20, 13], [16, 26], [10, 24], [18, 20], [16, 26], [19, 26], [10, 30]]
    shape:
      - {name: 'circle', radius: 0.4}
      - {name: 'circle', radius: 0.1}
    color: 'k'
