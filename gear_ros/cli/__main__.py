"""``python -m gear_ros.cli``: the same as ``gear-ros``."""
import sys

from gear_ros.cli import main

sys.exit(main())
