import sys

from deltaservo.sim.cli import main

sys.exit(main())
