%YAML 1.2
---
model_type: MEI
camera_name: omnicam
image_width: 1024
image_height: 1024
mirror_parameters:
   xi: 0.94999999999999996
distortion_parameters:
   k1: -0.01
   k2: 0.00050000000000000001
   p1: 0.00040000000000000002
   p2: -0.00029999999999999997
projection_parameters:
   gamma1: 224.
   gamma2: 228.5
   u0: 515.29999999999995
   v0: 508.69999999999999
