# The default virtual rig (scanpipe sim render / sim camera). Millimetres; the camera
# frame is OpenCV's (x right, y down, z forward). Every key is optional.
camera:
  width: 1280
  height: 1024
  fx: 3000            # focal lengths in pixels; or focal_length (mm) with pixel_size
  fy: 3000
  pixel_size: 5.3     # micrometres (presets: 1280x1024 5.3, 1920x1200 5.86)
  k1: -0.08           # Brown-Conrady, OpenCV's order
  k2: 0.05
  p1: 0.0005
  p2: -0.0003
  k3: 0.0
  bit_depth: 8        # 8, 12 or 16
  exposure: 1.0
  gain: 1.0
projector:
  width: 1280
  height: 800
  fx: 2200
  fy: 2200
  pose:               # the projector in the camera frame
    translation: [150, 0, 0]
    rotation_deg: [0, -16.7, 0]
  gamma: 1.0
  black: 0.02         # limited contrast
  white: 1.0
  focus_distance: 480
  defocus: 0.01       # blur sigma in projector pixels per mm from focus
# The table is tilted 45 degrees toward the camera and the part lies on it, as on a scanner
# whose camera looks down at the table: every view sees the part's top, and a full turn
# (scan --turntable 8) sees it from all round. A table square to a level camera would show
# a lying part edge-on.
turntable:
  axis_point: [0, 0, 500]
  axis_direction: [0, -0.7071068, -0.7071068]
  angles_deg: [0, 30, -30]
scene:
  mesh: builtin:part  # or an .off/.ply file (relative to this file)
  albedo: 0.6
  albedo_texture: 0.3
  scale: 1.0
  pose:                # the part on the table: its top face toward the axis direction
    rotation_deg: [-45, 0, 0]
noise:
  read_sigma: 2.0     # gray levels of an 8-bit image
  shot: 0.05
  ambient: 0.05
  seed: 1
patterns:
  gray_columns: true
  gray_rows: false
  inverse: true
  phase_steps: 4
  phase_period: 16
# How the rig is driven (scanpipe record). The simulator by default: its fake GigE Vision
# camera, reached through the real Aravis client, and its projector. A real rig names its
# camera (an Aravis id, a serial number or an IP address) and projector (window or
# dlpc350); every camera setting is read back and each adjustment reported.
capture:
  camera:
    device: sim
    pixel_format: Mono8   # Mono8, Mono10, Mono12, Mono16, Mono10Packed, Mono12Packed, Mono10p, Mono12p
    trigger: Software     # or the hardware line the projector's trigger output drives (Line0 ...)
    buffers: 4
    frame_retention_ms: 1000
    timeout_ms: 1000
    retries: 3            # re-triggers of a frame that timed out or arrived damaged
  projector:
    kind: sim             # sim, window (a screen, through OpenCV's highgui) or dlpc350 (USB)
    settle_ms: 0          # wait after a pattern is up, before the trigger
