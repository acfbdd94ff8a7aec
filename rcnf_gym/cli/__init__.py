"""The ``rcnf-gym`` command line, one module per command group: :mod:`~rcnf_gym.cli.data`
(collect, import-demos, build-benchmark, stats, show-episode, rollout), :mod:`~rcnf_gym.cli.train` (train,
calibrate, reference, combine), :mod:`~rcnf_gym.cli.evaluate`, :mod:`~rcnf_gym.cli.demo`,
:mod:`~rcnf_gym.cli.experiments` (run).

:func:`build_parser` is the parser, :func:`main` runs a command and raises (what Python code and
tests call), :func:`run` is the console entry point (one line per user error, exit status 2).

>>> [name for name in build_parser()._subparsers._group_actions[0].choices][:4]
['collect', 'import-demos', 'build-benchmark', 'train']
"""

from rcnf_gym.cli.app import USER_ERRORS, build_parser, main, run

__all__ = ["USER_ERRORS", "build_parser", "main", "run"]
