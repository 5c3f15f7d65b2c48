# srs7: read off srs7.urdf at q = 0 (hand frame 'hand') by
# `python tools/write_zero_reference.py`; do not edit by hand.
# Zero-reference-position description (Gupta 1986; qfb_drake.robot.zero_reference): every
# joint at zero, base coordinates, metres. axis = unit u_i, point = r_i on the axis;
# hand frame x = normal n, y = a x n, z = approach a.
name: srs7
joints:
- name: joint1
  axis: [0.0, 0.0, 1.0]
  point: [0.0, 0.0, 0.1575]
- name: joint2
  axis: [0.0, 1.0, 0.0]
  point: [0.0, 0.0, 0.36]
- name: joint3
  axis: [0.0, 0.0, 1.0]
  point: [0.0, 0.0, 0.5645]
- name: joint4
  axis: [0.0, 1.0, 0.0]
  point: [0.0, 0.0, 0.78]
- name: joint5
  axis: [0.0, 0.0, 1.0]
  point: [0.0, 0.0, 0.9645]
- name: joint6
  axis: [0.0, 1.0, 0.0]
  point: [0.0, 0.0, 1.18]
- name: joint7
  axis: [0.0, 0.0, 1.0]
  point: [0.0, 0.0, 1.261]
hand:
  point: [0.0, 0.0, 1.3059999999999998]
  normal: [1.0, 0.0, 0.0]
  approach: [0.0, 0.0, 1.0]
