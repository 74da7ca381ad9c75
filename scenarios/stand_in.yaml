# The foundation's stand-in controller (joint PD + static feedforward), for comparison.
name: stand_in
duration_s: 5.0
controller: stand_in
