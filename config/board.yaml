# The default rig (config/sim.yaml: same camera and projector) looking at a checkerboard
# in eight poses, for calibrating camera and projector:
#
#   scanpipe sim render --rig config/board.yaml -o out/board_recording
#   scanpipe calibrate out/board_recording -o out/calib.yaml
#
# Capture plan: the board (9 x 7 inner corners, 15 mm squares) about 500 mm away, the
# working distance, filling a good part of the frame; one view square on, the other seven
# tilted 20 to 30 degrees about different axes (a board square to the camera every time
# cannot separate the focal length from the distance), shifted a little so the corners
# cover the frame's middle and edges. Rows are decoded too (gray_rows, phase_rows): each
# corner is carried into the projector by its decoded column and row.
camera:
  width: 1280
  height: 1024
  fx: 3000
  fy: 3000
  k1: -0.08
  k2: 0.05
  p1: 0.0005
  p2: -0.0003
projector:
  width: 1280
  height: 800
  fx: 2200
  fy: 2200
  pose:
    translation: [150, 0, 0]
    rotation_deg: [0, -16.7, 0]
  black: 0.02
  white: 1.0
views:
  - {translation: [0, 0, 500], rotation_deg: [0, 0, 0]}
  - {translation: [10, -5, 520], rotation_deg: [30, 0, 5]}
  - {translation: [-8, 5, 490], rotation_deg: [-25, 25, 0]}
  - {translation: [5, 8, 530], rotation_deg: [5, -30, -5]}
  - {translation: [-5, -8, 480], rotation_deg: [-30, -10, 10]}
  - {translation: [0, 3, 510], rotation_deg: [15, 30, 0]}
  - {translation: [3, 0, 495], rotation_deg: [-20, -25, -10]}
  - {translation: [-3, 3, 525], rotation_deg: [25, -20, 15]}
scene:
  mesh: builtin:board
  checker: 15
noise:
  read_sigma: 1.0
  ambient: 0.1
patterns:
  gray_columns: true
  gray_rows: true
  phase_rows: true
  inverse: true
  phase_steps: 4
  phase_period: 16
