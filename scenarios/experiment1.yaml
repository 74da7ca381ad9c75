# Paper Sec. IV, experiment I: guidance and command scaling OFF, null-space
# balancer OFF: "the user was given unrestricted control over the hands" (no cues, no
# scaling, and none of the balancer's restrictions of the commanded CoM near the polygon's
# edge). In the paper's stance (support polygon from x = -3 cm to +7 cm) the user reaches as
# far as possible along x. Paper: right hand at 52.7 cm when the CoM crossed the front edge;
# then the robot began to tip, losing contact on its right foot.
name: experiment1
duration_s: 50.0
# The run goes on past a loss of balance (the CoM leaving the polygon), so that what follows
# it (a foot losing contact, a fall) is seen; a fall ends it.
stop_on_lost_balance: false
# The CoM starts over the centre of the support polygon (x = +2 cm), as in the paper.
keyframe: models/toro/paper_keyframe.yaml
teleop:
  enabled: true
  # The paper's user, the same model in all three experiments (teleop_drake.blocks.operator.
  # HumanOperatorConfig): told to reach as far as possible along x with the hands; it reaches
  # with both, and once it sees its right hand held it lets the left follow the cue it feels.
  operator: human
  haptics:
    guidance_enabled: false
  nullspace:
    enabled: false
