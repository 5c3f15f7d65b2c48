<?xml version="1.0"?>
<package format="2">
  <name>qfb_drake</name>
  <version>0.1.0</version>
  <description>
    Robot models for qfb_drake (Yuan 1988 quaternion-feedback control in Drake):
    t3_776.urdf (Cincinnati Milacron T3-776-like 6R arm) and srs7.urdf (7-DOF
    spherical-roll-spherical arm with KUKA LBR iiwa 14-like proportions).
    Load as package://qfb_drake/&lt;file&gt;.urdf; see README.md.
  </description>
  <maintainer email="qfb_drake@example.com">qfb_drake maintainers</maintainer>
  <license>BSD-3-Clause</license>
</package>
