<?xml version="1.0"?>
<opencv_storage>
<camera_matrix type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    720. 1.8 640.20000000000005 0. 715. 479.60000000000002 0. 0. 1.</data></camera_matrix>
<distortion_coefficients type_id="opencv-matrix">
  <rows>1</rows>
  <cols>4</cols>
  <dt>d</dt>
  <data>
    -0.32000000000000001 0.12 0.00080000000000000004
    -0.0011000000000000001</data></distortion_coefficients>
<xi>1.3500000000000001</xi>
</opencv_storage>
