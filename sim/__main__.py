"""``python -m sim``: the same as ``mavswarm-sim``."""

from sim.cli import main

raise SystemExit(main())
