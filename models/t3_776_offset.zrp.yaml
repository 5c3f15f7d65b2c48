# t3_776_offset: read off t3_776_offset.urdf at q = 0 (hand frame 'hand') by
# `python tools/write_zero_reference.py`; do not edit by hand.
# Zero-reference-position description (Gupta 1986; qfb_drake.robot.zero_reference): every
# joint at zero, base coordinates, metres. axis = unit u_i, point = r_i on the axis;
# hand frame x = normal n, y = a x n, z = approach a.
name: t3_776_offset
joints:
- name: joint1
  axis: [0.0, 0.0, 1.0]
  point: [0.0, 0.0, 0.0]
- name: joint2
  axis: [0.0, 1.0, 0.0]
  point: [0.0, 0.0, 0.0]
- name: joint3
  axis: [0.0, 1.0, 0.0]
  point: [0.0, 0.0, 1.1176]
- name: joint4
  axis: [1.0, 0.0, 0.0]
  point: [1.397, 0.0, 1.1176]
- name: joint5
  axis: [0.0, 1.0, 0.0]
  point: [1.397, 0.0, 1.1176]
- name: joint6
  axis: [1.0, 0.0, 0.0]
  point: [1.397, 0.1, 1.1176]
hand:
  point: [1.5494, 0.1, 1.1176]
  normal: [0.0, 0.0, -1.0]
  approach: [1.0, 0.0, 0.0]
