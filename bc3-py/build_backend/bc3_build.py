"""bc3's PEP 517 build backend: maturin's, after pointing the link step at a MuJoCo runtime.

bc3-envs links MuJoCo 3.17.0 dynamically (mujoco-rs reads MUJOCO_DYNAMIC_LINK_DIR). In a
checkout that ran scripts/bootstrap.sh, .cargo/config.toml already points at .deps/mujoco/lib
(and the CLI build's compiled crates are reused as they are). Otherwise the runtime comes from
the `mujoco` wheel, a build requirement: its library is copied into bc3-py/.mujoco-link (a
fixed directory, so that rebuilds reuse the compiled crates). At run time `import mujoco`
loads the same library before the extension (python/bc3/_runtime.py).
"""

import os
import pathlib
import shutil

import maturin

HERE = pathlib.Path(__file__).resolve().parent
PACKAGE = HERE.parent
REPO = PACKAGE.parent


def _mujoco_link_dir():
    """The directory holding libmujoco.so for the link step, or None where cargo's config has one."""
    if "MUJOCO_DYNAMIC_LINK_DIR" in os.environ:
        return None
    if (REPO / ".deps" / "mujoco" / "lib" / "libmujoco.so").is_file():
        return None
    try:
        import mujoco
    except ImportError as e:
        raise RuntimeError(
            "bc3 needs the mujoco 3.17.0 wheel to build (it is a build requirement: "
            "pip install mujoco==3.17.0, or build with build isolation)"
        ) from e
    libs = sorted(pathlib.Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    if not libs:
        raise RuntimeError(f"the mujoco package at {mujoco.__file__} holds no libmujoco.so*")
    link = PACKAGE / ".mujoco-link"
    link.mkdir(exist_ok=True)
    target = link / "libmujoco.so"
    if not target.is_file() or target.stat().st_size != libs[0].stat().st_size:
        tmp = link / "libmujoco.so.tmp"
        shutil.copyfile(libs[0], tmp)
        os.replace(tmp, target)
    return link


def _prepare():
    link = _mujoco_link_dir()
    if link is not None:
        os.environ["MUJOCO_DYNAMIC_LINK_DIR"] = str(link)


def get_requires_for_build_wheel(config_settings=None):
    return maturin.get_requires_for_build_wheel(config_settings)


def get_requires_for_build_sdist(config_settings=None):
    return maturin.get_requires_for_build_sdist(config_settings)


def prepare_metadata_for_build_wheel(metadata_directory, config_settings=None):
    return maturin.prepare_metadata_for_build_wheel(metadata_directory, config_settings)


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    _prepare()
    return maturin.build_wheel(wheel_directory, config_settings, metadata_directory)


def build_sdist(sdist_directory, config_settings=None):
    return maturin.build_sdist(sdist_directory, config_settings)


def get_requires_for_build_editable(config_settings=None):
    return maturin.get_requires_for_build_editable(config_settings)


def prepare_metadata_for_build_editable(metadata_directory, config_settings=None):
    return maturin.prepare_metadata_for_build_editable(metadata_directory, config_settings)


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    _prepare()
    return maturin.build_editable(wheel_directory, config_settings, metadata_directory)
