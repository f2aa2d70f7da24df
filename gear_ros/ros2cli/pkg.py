"""``ros2 pkg executables|list|prefix``: read the ament index (no rclpy)."""
import os

from gear_ros.ros2cli import ament, base


def add_arguments(parser):
    """Add the pkg verbs."""
    verbs = parser.add_subparsers(title='Commands', dest='_verb', metavar='')
    sub = verbs.add_parser('executables', help='Output a list of package specific executables')
    sub.add_argument('package_name', nargs='?', help='The package name')
    sub.add_argument('--full-path', action='store_true', default=False,
                     help='Show full path of each executable')
    sub.set_defaults(_verb_main=_executables)
    sub = verbs.add_parser('list', help='Output a list of available packages')
    sub.set_defaults(_verb_main=_list)
    sub = verbs.add_parser('prefix', help='Output the prefix path of a package')
    sub.add_argument('package_name', help='The package name')
    sub.add_argument('--share', action='store_true',
                     help='Show share directory for the package')
    sub.set_defaults(_verb_main=_prefix)
    parser.set_defaults(_verbs_parser=parser)


main = base.run_verb      # the selected verb, or the command help


def _executables(args):
    names = [args.package_name] if args.package_name else sorted(ament.packages_with_prefixes())
    for package_name in names:
        try:
            paths = ament.executable_paths(package_name)
        except ament.PackageNotFound:
            raise RuntimeError(f"Package '{package_name}' not found")
        for path in sorted(paths):
            print(path if args.full_path else f'{package_name} {os.path.basename(path)}')
    return 0


def _list(args):
    for name in sorted(ament.packages_with_prefixes()):
        print(name)
    return 0


def _prefix(args):
    try:
        prefix = ament.package_prefix(args.package_name)
    except ament.PackageNotFound:
        return 'Package not found'
    print(os.path.join(prefix, 'share', args.package_name) if args.share else prefix)
    return 0
