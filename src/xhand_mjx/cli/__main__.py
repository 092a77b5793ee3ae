"""`python -m xhand_mjx.cli`: the `xhand` command without its console script."""

from xhand_mjx.cli import main

main()
