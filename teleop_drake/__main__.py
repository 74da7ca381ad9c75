import sys

from teleop_drake.apps.cli import entry

sys.exit(entry())
