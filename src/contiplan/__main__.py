"""``python -m contiplan``: the same command line as the ``contiplan`` script."""

from contiplan.cli import main

main(prog_name="contiplan")
