# The default rig (config/sim.yaml: same camera, projector and turntable) with a
# checkerboard standing on its turntable, for calibrating the turntable's axis:
#
#   scanpipe sim render --rig config/turntable-board.yaml -o out/turntable_board
#   scanpipe calibrate-turntable out/turntable_board --calibration CALIB -o CALIB
#
# Capture plan: seven stops from -45 to +45 degrees. The board lies on the table (tilted
# 45 degrees toward the camera, as in config/sim.yaml), so every stop sees all its
# corners at the same slant and the turns spin it about the axis; its pose is found in
# each, and the axis is fitted to the turns between every two stops: wider turns fix the
# direction better, more stops average the corner noise. Beyond about 50 degrees each
# way the corner detector may start the 9 x 7 grid at the other end (a half-turn
# ambiguity of the board), so the plan stays within that.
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
turntable:
  axis_point: [0, 0, 500]
  axis_direction: [0, -0.7071068, -0.7071068]
  angles_deg: [-45, -30, -15, 0, 15, 30, 45]
scene:
  mesh: builtin:board   # 9 x 7 inner corners of 15 mm squares, a white margin
  checker: 15
  pose:                 # lying on the table like the part, 20 mm off the axis
    translation: [0, 20, 0]
    rotation_deg: [-45, 0, 0]
noise:
  read_sigma: 1.0
  ambient: 0.1
patterns:             # only the white frame is read: the fewest frames that decode
  gray_columns: true
  inverse: false
  phase_steps: 3
  phase_period: 16
