"""The field as a MuJoCo sensor plugin (``twin/field/native/magnet_field.c``): building it, loading it, configuring it.

The C source is compiled on first use against the installed ``mujoco`` wheel's headers and library, into
``$MAGTWIN_HOME/cache/plugin/<key>/`` (``twin.core.native``), where the key hashes the source, the mujoco version,
the platform and the compiler: a library built for another source or another MuJoCo is never loaded. Without a
C compiler (or with ``MAGTWIN_FIELD_ENGINE=python``) nothing is built and the twin computes the field in Python
(magpylib, the reference); ``field_engine()`` says which is in use. The plugin's sources and conventions: docs/field.md section 7.

``CC`` names the compiler (default ``cc``, then ``gcc``, ``clang``).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from twin.core import native
from twin.core.lazy import lazy_module

mujoco = lazy_module("mujoco")

PLUGIN_NAME = "magtwin.magnet_field"
SOURCE = Path(__file__).with_name("native") / "magnet_field.c"
LIBRARY_NAME = "libmagtwin_magnet_field.so"
RECORD = 19  # numbers per source record (the C file's RECORD)
KIND_DIPOLE = 2  # the shapes' kinds are theirs (twin.bench.shapes: plugin_kind)
SENSOR_NAMES = {"sensor": "B_sensor", "world": "B_world"}



def field_engine() -> str:
    """``"plugin"`` when the native field sensor is built and loaded in this process, else ``"python"``."""
    return "plugin" if plugin_library() is not None else "python"


def plugin_library() -> Path | None:
    """The loaded plugin library (built first if needed), or None when it cannot be: see ``unavailable_reason``."""
    return _loaded.get()


def unavailable_reason() -> str | None:
    return _loaded.reason()


def _build_and_load() -> tuple[Path | None, str | None]:
    if os.environ.get("MAGTWIN_FIELD_ENGINE", "").lower() == "python":
        return None, "MAGTWIN_FIELD_ENGINE=python"
    cc = native.compiler()
    if cc is None:
        return None, "no C compiler (set CC, or install cc/gcc/clang)"
    path = _cache_dir(cc) / LIBRARY_NAME
    if not path.exists():
        try:
            include, library = _mujoco_paths()
        except FileNotFoundError as err:
            return None, f"the plugin could not be built: {err}"
        problem = native.build_library(cc, SOURCE, path, [f"-I{include}"], [str(library), f"-Wl,-rpath,{library.parent}"])
        if problem:
            return None, problem
    try:
        mujoco.mj_loadPluginLibrary(str(path))
    except Exception as err:  # noqa: BLE001 - a library that does not load means the Python path
        return None, f"the plugin library {path} does not load: {err}"
    return path, None


def _compiler() -> str | None:
    return native.compiler()


def _mujoco_paths() -> tuple[Path, Path]:
    root = Path(mujoco.__file__).parent
    libs = sorted(root.glob("libmujoco*.so*")) + sorted(root.glob("libmujoco*.dylib"))
    if not libs:
        raise FileNotFoundError(f"no libmujoco in {root}")
    return root / "include", libs[0]


def _cache_dir(cc: str) -> Path:
    return native.cache_dir("plugin", SOURCE, cc, f"mujoco{mujoco.__version__}")


# --- configuration ---------------------------------------------------------------------------------------------

def source_records(field, model: str = "exact") -> np.ndarray:
    """The ``sources`` of a ``ToolField`` as plugin records (k, RECORD): every cylinder (polarization in its own
    frame, axial and diametral parts alike), or for ``model="dipole"`` one point dipole whose last three numbers
    are mu0 m / (4 pi) (T m^3, magnet frame), so that the C side needs no value of mu0."""
    from twin.bench.magnet import MU0

    s = field.sources
    if model == "dipole":
        return np.concatenate([[KIND_DIPOLE], s.centre, np.eye(3).ravel(), np.zeros(3),
                               MU0 / (4 * np.pi) * s.moment_vector])[None]
    dims = np.column_stack([s.dimensions, np.zeros((len(s), 3 - s.dimensions.shape[1]))])
    if s.shape.plugin_kind is None:
        raise ValueError(f"the field plugin has no kernel for a {s.shape.name} magnet (its field is Python's)")
    kind = s.shape.plugin_kind
    return np.column_stack([np.full(len(s), kind), s.positions, s.rotations.reshape(-1, 9), dims, s.polarizations])


def plugin_config(field, magnet_site: str, frames=tuple(SENSOR_NAMES), model: str = "exact") -> dict[str, str]:
    """The config of one plugin instance (strings, as MJCF holds them; numbers in full precision); ``frames``
    gives the frame of each of its sensors, in the order they are declared."""
    bad = [f for f in frames if f not in SENSOR_NAMES]
    if bad or not frames:
        raise ValueError(f"frames must be among {', '.join(SENSOR_NAMES)}, got {list(frames)!r}")
    numbers = " ".join(repr(float(v)) for v in source_records(field, model).ravel())
    return {"magnet_site": magnet_site, "frames": " ".join(frames), "sources": numbers,
            "background": " ".join(repr(float(v)) for v in field.background_T)}


# --- batched evaluation -------------------------------------------------------------------------------------

CHUNK = 1024  # configurations per batched forward pass


class BatchedField:
    """Forward kinematics and the plugin's field for many configurations at once: ``mujoco.batch`` forward
    passes to the position stage on ``nthread`` threads, over a copy of the model with contacts, constraints and
    limits switched off (the field needs only the kinematics). Not for use from several threads at once."""

    def __init__(self, assembly, nthread: int | None = None):
        from mujoco.batch import Batch

        from twin.core.parallel import default_workers, in_worker

        if not assembly.field_sensors:
            raise ValueError("the model has no field sensors (build_model(field_sensors=True))")
        self.assembly = assembly
        import copy

        model = copy.copy(assembly.model)
        off = mujoco.mjtDisableBit
        model.opt.disableflags |= int(off.mjDSBL_CONTACT) | int(off.mjDSBL_CONSTRAINT) | int(off.mjDSBL_LIMIT)
        self.model = model
        # one thread inside a worker process of a grid (its siblings use the other cores)
        self.batch = Batch(model, CHUNK, nthread=nthread or (1 if in_worker() else default_workers()))
        self.qpos = self.batch.bind("qpos")
        for name in ("site_xpos", "site_xmat", "sensordata"):  # outputs are copied out only once registered
            self.batch.bind(name)

    def evaluate(self, Q) -> tuple[np.ndarray, ...]:
        """(tool_pos, tool_rot, magnet_pos, magnet_rot, B_sensor, B_world) for configurations Q (N, 6)."""
        a, n = self.assembly, len(Q)
        out = [np.empty((n, 3)), np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3, 3)), np.empty((n, 3)),
               np.empty((n, 3))]
        s, w = a.field_sensors["sensor"], a.field_sensors["world"]
        for start in range(0, n, CHUNK):
            q = Q[start:start + CHUNK]
            k = len(q)
            self.qpos[:k, a.joint_qpos] = q
            self.batch.forward(ids=np.arange(k), stage=int(mujoco.mjtStage.mjSTAGE_POS))
            xpos, xmat, data = self.batch.bind("site_xpos"), self.batch.bind("site_xmat"), self.batch.bind("sensordata")
            rows = slice(start, start + k)
            out[0][rows], out[1][rows] = xpos[:k, a.tool_site], xmat[:k, a.tool_site].reshape(k, 3, 3)
            out[2][rows], out[3][rows] = xpos[:k, a.magnet_site], xmat[:k, a.magnet_site].reshape(k, 3, 3)
            out[4][rows], out[5][rows] = data[:k, s:s + 3], data[:k, w:w + 3]
        return tuple(out)


_loaded = native.LoadedOnce(_build_and_load)  # the loaded library's path (or None) and why not
