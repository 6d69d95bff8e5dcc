%YAML 1.2
---
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 299.90543240949364, 0.20000000000000001, 320.80000000000001,
       0., 298.40590524744619, 318.69999999999999, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ -0.20000000000000001, 0.050000000000000003, 0.001,
       -0.00050000000000000001 ]
xi: !!opencv-matrix
   rows: 1
   cols: 1
   dt: d
   data: [ 0.9938079899999066 ]
