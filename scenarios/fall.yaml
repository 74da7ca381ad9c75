# No controller: the robot falls and comes to rest on the ground.
name: fall
description: "No controller: the robot falls and comes to rest on the ground."
duration_s: 5.0
controller: none
stop_on_fall: false
