"""``python -m hs_robot.cli``: the same as the ``hs-robot`` command."""

import sys

from hs_robot.cli import main

sys.exit(main())
