"""`python -m evo_ued.cli`: the command line."""
from evo_ued.cli import main

raise SystemExit(main())
