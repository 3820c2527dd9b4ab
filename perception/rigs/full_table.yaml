# ttbot camera rig: cameras in OpenCV conventions, world frame of the table
# (origin at the centre of the playing surface, x toward the opponent, z up).
#   trigger_hz  all cameras are triggered together at this rate [Hz]
#   exposure_s  shutter time [s]; frames are stamped with the mid-exposure time
#   cameras     name, width/height [px], K (3x3 intrinsics [px]), dist (OpenCV
#               k1 k2 p1 p2 k3), R and t: camera_from_world (X_cam = R X_world + t [m])
#   pairs       stereo pairs [first, second] by camera name
# The default pair over the robot's half and its mirror image over the opponent's, all at 200 Hz.
# Written by `python -m perception.placement`.
# near_left: robot's half in view 100.0 %, ball radius 5.2-6.9 px
# near_right: robot's half in view 100.0 %, ball radius 5.2-6.9 px
# far_left: robot's half in view 12.5 %, ball radius 5.2-6.9 px
# far_right: robot's half in view 12.5 %, ball radius 5.2-6.9 px
trigger_hz: 200.0
exposure_s: 0.001
cameras:
- name: near_left
  width: 640
  height: 480
  K:
  - [640.0, 0.0, 319.5]
  - [0.0, 640.0, 239.5]
  - [0.0, 0.0, 1.0]
  dist: [0.0, 0.0, 0.0, 0.0, 0.0]
  R:
  - [0.0, -0.9976836927, 0.06802388814]
  - [-1.0, -0.0, 0.0]
  - [0.0, -0.06802388814, -0.9976836927]
  t: [0.1360477763, -0.685, 2.414848029]
- name: near_right
  width: 640
  height: 480
  K:
  - [640.0, 0.0, 319.5]
  - [0.0, 640.0, 239.5]
  - [0.0, 0.0, 1.0]
  dist: [0.0, 0.0, 0.0, 0.0, 0.0]
  R:
  - [0.0, -0.9976836927, -0.06802388814]
  - [-1.0, 0.0, -0.0]
  - [0.0, 0.06802388814, -0.9976836927]
  t: [-0.1360477763, -0.685, 2.414848029]
- name: far_left
  width: 640
  height: 480
  K:
  - [640.0, 0.0, 319.5]
  - [0.0, 640.0, 239.5]
  - [0.0, 0.0, 1.0]
  dist: [0.0, 0.0, 0.0, 0.0, 0.0]
  R:
  - [0.0, -0.9976836927, 0.06802388814]
  - [-1.0, -0.0, 0.0]
  - [0.0, -0.06802388814, -0.9976836927]
  t: [0.1360477763, 0.685, 2.414848029]
- name: far_right
  width: 640
  height: 480
  K:
  - [640.0, 0.0, 319.5]
  - [0.0, 640.0, 239.5]
  - [0.0, 0.0, 1.0]
  dist: [0.0, 0.0, 0.0, 0.0, 0.0]
  R:
  - [0.0, -0.9976836927, -0.06802388814]
  - [-1.0, 0.0, -0.0]
  - [0.0, 0.06802388814, -0.9976836927]
  t: [-0.1360477763, 0.685, 2.414848029]
pairs:
- [near_left, near_right]
- [far_left, far_right]
