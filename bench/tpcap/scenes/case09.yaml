# case09: TPCAP, the Trajectory Planning Competition of Automated Parking (IEEE ITSC 2022), preliminary-round case; (c) 2022 Bai Li, BSD 2-Clause (bench/tpcap/cases/LICENSE).
# Converted by bench/tpcap/convert.py: lengths x 0.0714286 (the 2.8 m wheelbase -> the shipped car's 0.2), phi = 0.
description: TPCAP case09, scaled by 0.0714286
start: [1.09808102345, -0.264747690121, 0.495551673486, 0.0]
goal: [-0.266524520256, -0.140369580668, 0.694738276197, 0.0]
obstacles:
- - [-1.1968443715, 0.185612668519]
  - [-0.129815936001, 0.0886100834732]
  - [-0.496861088803, -0.217260877195]
  - [-1.5638895243, -0.12025829215]
- - [0.119157365616, 0.0659761469625]
  - [1.18618580112, -0.031026438083]
  - [0.819140648315, -0.336897398751]
  - [-0.247887787186, -0.239894813706]
duration: 60.0
