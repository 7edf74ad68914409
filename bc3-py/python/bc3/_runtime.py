"""What the extension needs at run time, found without any setup step: MuJoCo's library (from
the `mujoco` wheel, loaded before the extension, which links against it) and Gymnasium's
model XMLs (the files `gymnasium.make` reads, so both envs load the same models)."""

import os
import pathlib

MUJOCO_VERSION = "3.17.0"


def load_mujoco():
    """Imports mujoco, which loads libmujoco.so.3.17.0 into the process for the extension."""
    try:
        import mujoco
    except ImportError as e:
        raise ImportError(
            f"bc3 needs MuJoCo's runtime from the mujoco=={MUJOCO_VERSION} package, which is not "
            f"installed: pip install mujoco=={MUJOCO_VERSION}"
        ) from e
    if mujoco.__version__ != MUJOCO_VERSION:
        raise ImportError(
            f"bc3 was built against MuJoCo {MUJOCO_VERSION}, but mujoco {mujoco.__version__} is "
            f"installed: pip install mujoco=={MUJOCO_VERSION}"
        )


def assets_dir():
    """Directory of the MuJoCo tasks' XMLs: $BC3_MUJOCO_ASSETS, else Gymnasium's own."""
    override = os.environ.get("BC3_MUJOCO_ASSETS")
    if override:
        return override
    import gymnasium

    path = pathlib.Path(gymnasium.__file__).resolve().parent / "envs" / "mujoco" / "assets"
    if not (path / "hopper.xml").is_file():
        raise FileNotFoundError(
            f"Gymnasium's MuJoCo model files are not at {path}: reinstall gymnasium "
            "(pip install --force-reinstall gymnasium), or point BC3_MUJOCO_ASSETS at a "
            "directory holding hopper.xml, ant.xml, ..."
        )
    return str(path)
