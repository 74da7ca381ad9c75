import sys

from teleop_drake.apps.cli import main

sys.exit(main())
