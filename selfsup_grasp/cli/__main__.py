import sys

from selfsup_grasp.cli import main

sys.exit(main())
