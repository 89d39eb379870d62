"""`python -m ramo_drake.cli`: the `ramo-drake` command."""

from ramo_drake.cli import main_entry

main_entry()
