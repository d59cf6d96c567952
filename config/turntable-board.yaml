# The default rig (config/sim.yaml: same camera, projector and turntable) with a
# checkerboard standing on its turntable, for calibrating the turntable's axis:
#
#   scanpipe sim render --rig config/turntable-board.yaml -o out/turntable_board
#   scanpipe calibrate-turntable out/turntable_board --calibration CALIB -o CALIB
#
# Capture plan: seven stops from -45 to +45 degrees. The board's pose is found in each
# (the corners must all be seen: beyond about 50 degrees they foreshorten too far), and
# the axis is fitted to the six turns from the first stop; wider turns fix its direction
# better, more stops average the corner noise. The board stands 40 mm in front of the
# axis and leans back 15 degrees, so the turns move it in depth as well as across.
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
  axis_direction: [0, -1, 0]
  angles_deg: [-45, -30, -15, 0, 15, 30, 45]
scene:
  mesh: builtin:board   # 9 x 7 inner corners of 15 mm squares, a white margin
  checker: 15
  pose:
    translation: [0, 0, -40]
    rotation_deg: [-15, 0, 0]
noise:
  read_sigma: 1.0
  ambient: 0.1
patterns:             # only the white frame is read: the fewest frames that decode
  gray_columns: true
  inverse: false
  phase_steps: 3
  phase_period: 16
