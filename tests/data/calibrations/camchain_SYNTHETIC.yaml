# SYNTHETIC example in Kalibr camchain layout (values from the vector sets above)
cam0:
  camera_model: omni
  intrinsics: [0.95, 224.0, 228.5, 515.3, 508.7]
  distortion_model: radtan
  distortion_coeffs: [-0.01, 0.0005, 0.0004, -0.0003]
  resolution: [1024, 1024]
  rostopic: /cam0/image_raw
  cam_overlaps: []
  T_cam_imu:
  - [1.0, 0.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
  timeshift_cam_imu: 0.0
cam1:
  camera_model: ds
  intrinsics: [-0.18, 0.59, 158.3, 158.2, 254.9, 256.9]
  distortion_model: none
  distortion_coeffs: []
  resolution: [512, 512]
  rostopic: /cam1/image_raw
  T_cn_cnm1:
  - [0.0, -1.0, 0.0, 0.05]
  - [1.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
cam2:
  camera_model: eucm
  intrinsics: [0.5903, 1.1275, 460.8, 459.4, 365.9, 249.3]
  distortion_model: none
  distortion_coeffs: []
  resolution: [752, 480]
  rostopic: /cam2/image_raw
cam3:
  camera_model: pinhole
  intrinsics: [285.72, 286.03, 424.31, 400.17]
  distortion_model: equidistant
  distortion_coeffs: [-0.00667, 0.0412, -0.0383, 0.0069]
  resolution: [848, 800]
  rostopic: /cam3/image_raw
cam4:
  camera_model: pinhole
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  distortion_model: radtan
  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
  resolution: [752, 480]
  rostopic: /cam4/image_raw
