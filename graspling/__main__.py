"""`python -m graspling …` is the `graspling` command."""

import sys

from graspling.cli import main

sys.exit(main())
