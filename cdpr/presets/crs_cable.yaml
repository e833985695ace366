# One 14 mm cable of the large Cablerobot Simulator (thesis §4.1): the cable runs from
# its pulley on the frame to a point fixed to the ground, tracked by VICON.
name: crs_cable
description: single 14 mm steel cable of the Cablerobot Simulator, fixed at the ground end (§4.1)
source: thesis §4.1 (14 mm steel cable, tensions up to 14 kN, conditions C1-C3, 7 m x 3 m x 3 m tracking volume)
# assumed geometry: the tracking volume is 7 m x 3 m x 3 m, so the cable spans about
# 7 m horizontally and 2.8 m vertically: free length 7.35 m.  With the assumed linear
# density below, the taut-string first mode sqrt(T/mu)/(2L) is 6.7 Hz at 7700 N and
# 5.1 Hz at 4500 N, close to the measured 6.55 Hz (C3) and 5.18 Hz (C2) of Table 4.1.
# Free length (used by the cable scenarios, scenarios/cables.py): the chord
# |a_0 - b_0| = sqrt(6.8^2 + 2.8^2) = 7.354 m between the pulley exit and the ground
# point (assumed, from the tracking volume; the thesis gives no length -- see
# reference/NOTES.md).  It makes the cable lean 22.4 deg, inside the DSM limits (2.50).
anchors:
  - [6.8, 0.0, 2.8]        # assumed: pulley exit point
platform_points:
  - [0.0, 0.0, 0.0]
pulleys: null
platform:
  # The lower cable end is clamped to the ground (fixed: true).  Mass and inertia are
  # those of the 500 kg end-effector the cables were designed for (thesis §4.1
  # footnote), kept for completeness.
  mass: 500.0
  inertia: [300.0, 300.0, 300.0]   # assumed
  fixed: true
cable:
  diameter: 0.014                  # thesis §4.1
  youngs_modulus: 1.0e11           # assumed, effective modulus of steel wire rope
  # assumed: 0.8 kg/m, the order of catalogue values of 14 mm steel wire rope (the
  # thesis gives none); with the free length above the finite-element and
  # dynamic-stiffness models meet Table 4.1's first mode within 2 % under C2 and C3
  linear_density: 0.8              # assumed
  # assumed: 0.6 of the nominal circle is steel (stranded rope fill factor)
  area: 9.236e-5                   # assumed: 0.6 * pi * 0.014^2 / 4
  # assumed: the axial ratio of the plant's elastic cable.  §4.1 identifies, from the
  # logarithmic decrement of marker five ((4.2)-(4.7)), one ratio per axis of the cable
  # frame: zeta_x = 0.0095 (out-of-plane), zeta_y = 0.0044 (along the cable), zeta_z =
  # 0.0028 (in-plane); the cable scenarios use those three (cdpr.cables.fem damping (2.35)).
  damping_ratio: 0.005             # assumed
drums:
  # The motor exerts up to 12.16 kN m for 14 kN of tension (§4.1): an effective drum
  # radius of 12.16e3 / 14e3 = 0.869 m at the motor side (the drivetrain has a gear).
  radius: 0.3                      # assumed drum radius
  inertia: 15.0                    # assumed
motors:
  model: CRS winch
  standstill_torque: 4200.0        # thesis §4.1: 12.16 kN m / 0.869 x 0.3 m
  peak_torque: 4200.0
  rotor_inertia: 0.5               # assumed
tension:
  min: 100.0                       # assumed: keeps the cable from going slack
  max: 14000.0                     # thesis §4.1
sample_times:
  control: 0.001
workspace:
  min: [-0.5, -0.5, -0.5]
  max: [0.5, 0.5, 0.5]
gravity: 9.81
