"""`python -m orchestrator.cli ...`: the same as the `foresight` command."""

import sys

from orchestrator.cli import main

sys.exit(main())
