"""``python -m rcnf_gym.cli``: the ``rcnf-gym`` command."""

import sys

from rcnf_gym.cli import run

sys.exit(run())
