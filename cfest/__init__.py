"""cfest: contact force estimation for position-controlled legged robots, from their logs.

The data flow: a log (`cfest.logs.read_log`) -> aligned signals (`cfest.align.align`)
-> reconstructed state (`cfest.reconstruct.reconstruct_state`) -> forces
(`cfest.estimate.estimate_forces`, Zhang et al. eq. 25) -> scores
(`cfest.scoring`) and recordings (`cfest.recording`). `cfest.pipeline.run_estimate`
runs the whole chain on one log.

The names below load their modules on first use, so ``import cfest`` (and the
command line's start) does not pay for numpy, pinocchio and scipy until they
are needed.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cfest.config import RobotConfig, load_config
    from cfest.errors import CfestError
    from cfest.forces import ForceEstimate
    from cfest.model import RobotModel, load_model
    from cfest.pipeline import EstimateOptions, EstimateResult, run_estimate
    from cfest.signals import SignalSet, Stream
    from cfest.state import RobotState

__version__ = "0.1.0"

_HOME = {
    "CfestError": "cfest.errors",
    "EstimateOptions": "cfest.pipeline",
    "EstimateResult": "cfest.pipeline",
    "ForceEstimate": "cfest.forces",
    "RobotConfig": "cfest.config",
    "RobotModel": "cfest.model",
    "RobotState": "cfest.state",
    "SignalSet": "cfest.signals",
    "Stream": "cfest.signals",
    "load_config": "cfest.config",
    "load_model": "cfest.model",
    "run_estimate": "cfest.pipeline",
}

__all__ = [
    "CfestError",
    "EstimateOptions",
    "EstimateResult",
    "ForceEstimate",
    "RobotConfig",
    "RobotModel",
    "RobotState",
    "SignalSet",
    "Stream",
    "__version__",
    "load_config",
    "load_model",
    "run_estimate",
]


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module 'cfest' has no attribute '{name}'")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    """The public names, each once (not this module's own imports)."""
    return sorted(__all__)
