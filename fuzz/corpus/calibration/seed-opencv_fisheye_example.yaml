%YAML 1.2
---
image_width: 1280
image_height: 1024
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 348.14945923819181, 0., 644.86160835239434, 0.,
       349.35629704066832, 507.75139505879565, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 4
   cols: 1
   dt: d
   data: [ -0.046502251487677698, 0.006864604620879896,
       0.00015953690960176896, 0.00069802257941196141 ]
