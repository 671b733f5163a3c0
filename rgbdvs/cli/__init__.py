"""The command-line verbs of ``python -m rgbdvs``: one thin module per verb."""
