"""rcnf-gym: runtime anomaly detection for robot manipulation as gymnasium environments.

Importing the package is light: it registers the environment ids with gymnasium and loads
nothing heavy (no torch, no MuJoCo scene); those load when first used. The subpackages export
their public names: ``rcnf_gym.envs``, ``rcnf_gym.wrappers``, ``rcnf_gym.detectors``,
``rcnf_gym.anomalies``, ``rcnf_gym.data``, ``rcnf_gym.eval``; the pipeline's shared numbers
(:data:`HORIZON`, :data:`NUM_POINTS`, :data:`WINDOW`) are in :mod:`rcnf_gym.constants`.
"""

from rcnf_gym.constants import HORIZON, NUM_POINTS, WINDOW
from rcnf_gym.envs.registration import register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["HORIZON", "NUM_POINTS", "WINDOW", "__version__", "register_envs"]
