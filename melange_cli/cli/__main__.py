"""`python -m melange_cli.cli`: the `melange` command."""

from . import main

main()
