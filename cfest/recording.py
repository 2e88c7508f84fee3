"""Rerun recordings (.rrd) of an estimate: the robot, its contact forces and plots.

`write_recording` writes one recording per log. It holds:

* the robot from its URDF, animated by the reconstructed base pose and joint
  angles, with arrows at each contact for the estimated force (the split
  force, labelled, where the estimate is not observable) and the measured
  force, and the total contact wrench at the base (`cfest.recording_scene`);
* plots of estimated vs measured vs desired force per contact and axis, body
  height, joint positions vs commands, and the contact phases as a state
  timeline (`cfest.recording_series`);
* a default layout like Zhang et al.'s Fig. 4 (`cfest.recording_blueprint`).

Everything per sample is sent with `send_columns` on two timelines,
``log_time`` (the log's stamps) and ``sample``. Plots carry every sample; the
3D scene is drawn at `SCENE_RATE_HZ` by default, which keeps a long log's file
small while animating smoothly. The file is written under a temporary name
and renamed into place, so a failed run leaves no partial .rrd behind.

`viewer_command` says how ``cfest view`` opens a recording.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import rerun as rr

from cfest.errors import DataError, OutputError, UsageError
from cfest.logs.atomic import atomic_output
from cfest.pipeline import EstimateResult
from cfest.recording_blueprint import default_blueprint
from cfest.recording_kinematics import SceneKinematics, scene_kinematics
from cfest.recording_scene import log_force_arrows, log_robot, log_world, robot_entity, urdf_tree
from cfest.recording_series import (
    log_body_height,
    log_contact_phases,
    log_force_plots,
    log_joint_plots,
)
from cfest.recording_timeline import Timeline

RERUN_VERSION = "0.41.0"
SCENE_RATE_HZ = 100.0

# What rerun raises on data it cannot log (strict mode) or a file it cannot write.
_RERUN_ERRORS = (ValueError, TypeError, RuntimeError, OSError)


def write_recording(
    path: str | Path,
    result: EstimateResult,
    *,
    spawn: bool = False,
    application_id: str = "cfest",
    scene_rate_hz: float | None = SCENE_RATE_HZ,
) -> None:
    """Write a Rerun recording of one estimate.

    Args:
        path: The .rrd file to write (replaced if it exists).
        result: The estimate (`cfest.pipeline.run_estimate`).
        spawn: Open the viewer on the file once it is written.
        application_id: Rerun application id; recordings with the same id share
            the viewer's layout.
        scene_rate_hz: Rate of the 3D scene (robot pose and arrows) [Hz]; None
            draws every sample. Plots always carry every sample.

    Raises:
        UsageError: `scene_rate_hz` is not None and not a finite rate > 0.
        DataError: The signals, state and forces do not share one timeline.
        ModelMismatch: A force sensor's frame is not in the URDF.
        ConfigError: Rerun cannot read the robot's URDF.
        OutputError: The file cannot be written, or no viewer is found for `spawn`.
    """
    if scene_rate_hz is not None and not (math.isfinite(scene_rate_hz) and scene_rate_hz > 0):
        raise UsageError(f"scene_rate_hz {scene_rate_hz!r}: expected a rate > 0 in Hz, or None")
    path = Path(path)
    timeline = Timeline(_stamps(result))
    kin = scene_kinematics(
        result.robot, result.state.q, result.signals, timeline.every(scene_rate_hz)
    )
    tree = urdf_tree(result.robot.config.urdf)
    blueprint = default_blueprint(result, robot_entity(tree))
    with atomic_output(path, overwrite=True) as tmp:
        rec = rr.RecordingStream(application_id)
        try:
            rec.save(tmp, default_blueprint=blueprint)
            _log_everything(rec, timeline, result, kin, tree)
            rec.flush()
        except _RERUN_ERRORS as err:
            raise OutputError(f"cannot write recording '{path}': {err}") from err
        finally:
            rec.disconnect()
    if spawn:
        _open_viewer(path)


def viewer_command(path: str | Path) -> list[str] | None:
    """The command that opens a recording in the Rerun viewer shipped by rerun-sdk.

    Only the viewer installed with the rerun-sdk package cfest writes with is
    used (a different version may not read the file). None when it is not
    installed; ``pip install rerun-sdk==0.41.0`` installs it.
    """
    executable = _rerun_executable()
    return None if executable is None else [str(executable), str(path)]


def _log_everything(
    rec: rr.RecordingStream,
    timeline: Timeline,
    result: EstimateResult,
    kin: SceneKinematics,
    tree: rr.urdf.UrdfTree,
) -> None:
    rec.send_recording_name(result.path.name)
    rec.send_recording_start_time_nanos(int(timeline.stamp_ns[0]))
    log_world(rec)
    log_robot(rec, timeline, result, tree, kin.scene_index)
    log_force_arrows(rec, timeline, result, kin)
    log_body_height(rec, timeline, result, kin)
    log_force_plots(rec, timeline, result, kin)
    log_joint_plots(rec, timeline, result)
    log_contact_phases(rec, timeline, result)


def _stamps(result: EstimateResult) -> np.ndarray:
    """The estimate's stamps, checked to be the signals', state's and forces' alike."""
    stamps = result.forces.stamp_ns
    for name in ("signals", "state"):
        other = getattr(result, name).stamp_ns
        if len(other) != len(stamps) or not np.array_equal(other, stamps):
            raise DataError(
                f"recording: {name} has {len(other)} samples and forces {len(stamps)}, "
                "or their stamps differ; they must share one timeline"
            )
    return np.asarray(stamps, dtype=np.int64)


def _rerun_executable() -> Path | None:
    try:
        import rerun_cli
    except ImportError:
        return None
    folder = Path(rerun_cli.__file__).parent
    suffix = ".exe" if sys.platform.startswith("win") else ""
    candidates = [folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun", folder / f"rerun{suffix}"]
    return next((c for c in candidates if c.is_file()), None)


def _open_viewer(path: Path) -> None:
    command = viewer_command(path)
    if command is None:
        raise OutputError(
            f"wrote '{path}', but no Rerun viewer is installed; install it with "
            f"'pip install rerun-sdk=={RERUN_VERSION}' and run 'cfest view {path}'"
        )
    try:
        subprocess.Popen(command, start_new_session=True)
    except OSError as err:
        raise OutputError(f"wrote '{path}', but the viewer did not start: {err}") from err
