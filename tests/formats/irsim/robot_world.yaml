# IR-SIM's documented single-robot world (usage/02robot_world): the robot section is one
# mapping, not a list. Written for pfarena's tests from IR-SIM's YAML documentation.
world:
  height: 10
  width: 10
  step_time: 0.1
  sample_time: 0.1
  offset: [0, 0]

robot:
  kinematics: {name: 'diff'}
  shape: {name: 'circle', radius: 0.2}
  state: [1, 1, 0]
  goal: [9, 9, 0]
  color: 'g'
  plot:
    show_trajectory: True
    show_goal: True
