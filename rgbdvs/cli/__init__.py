"""The command-line verbs of ``python -m rgbdvs``: one thin module per verb."""


def add_run_arguments(p, *, device_help: str = "cpu or cuda") -> None:
    """The options every verb about one run takes: its scale, tag, precision and device."""
    from rgbdvs.precision import PRECISIONS
    from rgbdvs.scales import SCALES

    p.add_argument("--scale", required=True, choices=list(SCALES))
    p.add_argument("--run", required=True, help="the run's tag, e.g. A_A1_seed0")
    p.add_argument("--precision", choices=list(PRECISIONS), default="fp32",
                   help="the precision asked for (a scale's own wins: Scale.precision_of)")
    p.add_argument("--device", default="cpu", help=device_help)
