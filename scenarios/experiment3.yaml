# Paper Sec. IV, experiment III: guidance and command scaling ON, null-space
# balancer ON. Paper: the CoM stayed near the polygon's centre until both hands were near
# 60 cm; both hands reached 91.4 cm; cue forces were negligible except when the hands were
# beyond about 85 cm.
name: experiment3
description: "Paper experiment III: guidance, command scaling and the null-space balancer on (the main job)."
duration_s: 50.0
# The run goes on past a loss of balance (the CoM leaving the polygon), so that what follows
# it (a foot losing contact, a fall) is seen; a fall ends it.
stop_on_lost_balance: false
# The CoM starts over the centre of the support polygon (x = +2 cm), as in the paper.
keyframe: models/toro/paper_keyframe.yaml
teleop:
  enabled: true
  # The paper's user, the same model in all three experiments (teleop_drake.maths.human_arm.
  # HumanOperatorConfig): told to reach as far as possible along x with the hands; it reaches
  # with both, and once it sees its right hand held it lets the left follow the cue it feels.
  operator: human
  haptics:
    guidance_enabled: true
  nullspace:
    enabled: true
