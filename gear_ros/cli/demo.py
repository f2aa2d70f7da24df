"""``gear-ros demo``: the main job of ``make demo``."""
from pathlib import Path
import sys

from gear_ros.cli import claims, figures

NAME = 'demo'
HELP = "the main job: the study's figures and the claims report (and the closed loop)"


def add_arguments(parser):
    """Register the verb's options."""
    parser.add_argument('--out', type=Path, default=Path('out'),
                        help='output directory (default: out)')
    parser.add_argument('--skip-study', action='store_true',
                        help='skip the figures and the claims report')


def run(args):
    """Run the verb."""
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.skip_study:
        print('== figures', flush=True)
        figures.run(_ns(out=args.out / 'figures', workers=None))
        print('== claims', flush=True)
        claims.run(_ns(out=args.out / 'claims.md', workers=None))
    print(f'done: open {args.out}/claims.md and {args.out}/figures/', file=sys.stderr)
    return 0


def _ns(**kwargs):
    import argparse
    return argparse.Namespace(**kwargs)
