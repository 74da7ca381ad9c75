import sys

from teleop_drake.cli import main

sys.exit(main())
