# A 100 N push for 0.1 s at the pelvis, forward, while standing: below the ankle strategy's
# bound m w d = 123 N for the CoM over the centroid, 5 cm from the front edge
# (balance-bounds.md). The largest forward push survived is about 120 N (README, Robustness).
name: push_forward
description: "A 100 N push for 0.1 s at the pelvis, forward, while standing."
duration_s: 5.0
pushes:
  - {body: pelvis, force_N: [100.0, 0.0, 0.0], start_s: 1.0, duration_s: 0.1}
