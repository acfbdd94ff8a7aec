"""Experiments as files: ``experiments/NAME.toml`` declares every step of a run (data, benchmark,
train, combine, calibrate, reference, evaluate, plots) with every setting, and
:func:`~rcnf_gym.experiments.runner.run_experiment` (``rcnf-gym run``) runs the steps that are
not done by the library functions behind the commands.

:mod:`~rcnf_gym.experiments.schema` reads and checks a file, :mod:`~rcnf_gym.experiments.plan`
orders its steps by what each reads and writes and says which are done,
:mod:`~rcnf_gym.experiments.runner` runs them, and :mod:`~rcnf_gym.experiments.selection` joins
one member per task from candidate runs (``combine --select-on``).

>>> from rcnf_gym.experiments import STAGES
>>> STAGES[:3]
('data', 'benchmark', 'train')
"""

from rcnf_gym.experiments.plan import Plan, build_plan
from rcnf_gym.experiments.runner import run_experiment
from rcnf_gym.experiments.schema import STAGES, Experiment, Step, load_experiment, parse_experiment
from rcnf_gym.experiments.selection import combine_members

__all__ = [
    "STAGES",
    "Experiment",
    "Plan",
    "Step",
    "build_plan",
    "combine_members",
    "load_experiment",
    "parse_experiment",
    "run_experiment",
]
