"""``--rate`` of the ``--dry-run`` commands (run, study): the particle-steps per second the
cost is priced at."""
from ..errors import InputError


def add_rate_option(p, what):
    p.add_argument("--rate", type=float, metavar="PSTEPS",
                   help=f"with --dry-run: price {what} at this many particle-steps per second "
                        "(default: 2.5e7, two cores of the reference machine; `./drumdem bench` "
                        "measures yours)")


def check_rate(args, what):
    """Refuse --rate without --dry-run, or one that is not a positive finite number."""
    if args.rate is not None and not args.dry_run:
        raise InputError("--rate", args.rate, f"prices {what} for --dry-run only")
    if args.rate is not None and not (args.rate > 0 and args.rate < float("inf")):
        raise InputError("--rate", args.rate, "must be a positive number of particle-steps per second")
