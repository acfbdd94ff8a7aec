"""rcnf-gym: runtime anomaly detection for robot manipulation as gymnasium environments.

Importing the package is light: it registers the environment ids with gymnasium and loads
nothing heavy (no torch, no MuJoCo scene); those load when first used.
"""

from rcnf_gym.envs.registration import register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["__version__", "register_envs"]
