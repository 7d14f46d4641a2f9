%YAML 1.2
---
calibration_time: "SYNTHETIC example written by gen_vectors.py"
nFrames: 23
image_width: 1280
image_height: 960
flags: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 720., 1.8, 640.20000000000005, 0., 715., 479.60000000000002,
       0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ -0.32000000000000001, 0.12, 0.00080000000000000004,
       -0.0011000000000000001 ]
xi: 1.3500000000000001
rms: 0.28710000000000002
