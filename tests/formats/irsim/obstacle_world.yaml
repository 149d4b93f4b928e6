# IR-SIM's documented obstacle world ("Example 2: Configuring Various Obstacles" and
# usage/03obstacle_world): one differential robot and a circle, a rotated rectangle
# and a line string. Written for pfarena's tests from IR-SIM's YAML documentation.
world:
  height: 10  # the height of the world
  width: 10   # the width of the world
  step_time: 0.1  # 10 Hz calculate each step
  sample_time: 0.1  # 10 Hz for render and data extraction
  offset: [0, 0] # the offset of the world on x and y
  collision_mode: 'stop'  # 'stop', 'unobstructed', 'reactive'

robot:
  - kinematics: {name: 'diff'}  # omni, diff, acker
    shape: {name: 'circle', radius: 0.2}
    state: [1, 1, 0]
    goal: [9, 9, 0]
    behavior: {name: 'dash'} # move toward the goal directly

obstacle:
  - shape: {name: 'circle', radius: 1.0}
    state: [5, 5, 0]

  - shape: {name: 'rectangle', length: 1.5, width: 1.2}
    state: [6, 5, 1]

  - shape: {name: 'linestring', vertices: [[5, 5], [4, 0], [1, 6]] }
    state: [0, 0, 0]
    unobstructed: True
