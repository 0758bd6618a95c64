"""Static calibration data: measurements of a robot held still in a few
configurations, with zero or known external loads."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..core import AbstractForceModel


class StaticData:
    """N measurements of C static configurations (NumPy, SI).

    **Arguments:**

    - `config` (N,): which configuration each row measures (any labels; rows with the
        same label are repeated measurements of one configuration).
    - `tensions` (N, n): the measured actuation of each row (N for tendons).
    - `outputs` (N, size): the measured model output of each row, in the model's
        output coordinates (`model.output_space.coordinate_names`, e.g. the shape
        sensor's `x1, y1, z1, …`) and in the **sensor's** frame; NaN where a value is
        missing.
    - `load` (C, d) or None: the known external load of each configuration (first
        appearance order of `config`), in the model's load coordinates
        (`model.load_names`, SI); None for no load.
    - `load_at` (C,) or None: where each configuration's load acts: None (or an entry
        None) for the model's own load (a tip force), else an arc length (m) of a
        point force (the spatial robot).
    - `load_frame`: "base" (the default) or "sensor": the frame of a known force
        (its first three components). A weight hung from the robot points along
        gravity, which is known in the sensor's frame when the camera is level.
    """

    def __init__(self, config: Sequence, tensions, outputs, *, load=None,
                 load_at: Sequence[float | None] | None = None, load_frame: str = "base"):
        config = np.asarray(config)
        tensions = np.asarray(tensions, dtype=float)
        outputs = np.asarray(outputs, dtype=float)
        if config.ndim != 1 or config.shape[0] == 0:
            raise ValueError(f"StaticData: config must be a non-empty 1-D array of labels, got shape {config.shape}")
        N = config.shape[0]
        if tensions.ndim != 2 or tensions.shape[0] != N:
            raise ValueError(f"StaticData: tensions must have shape (N={N}, n), got {tensions.shape}")
        if outputs.ndim != 2 or outputs.shape[0] != N:
            raise ValueError(f"StaticData: outputs must have shape (N={N}, size), got {outputs.shape}")
        if not np.all(np.isfinite(tensions)):
            rows = np.flatnonzero(~np.all(np.isfinite(tensions), axis=1)).tolist()[:5]
            raise ValueError(f"StaticData: tensions must be finite (rows {rows})")
        if np.any(np.isinf(outputs)):
            raise ValueError("StaticData: outputs must be finite or NaN (missing), not inf")
        labels, first, index = np.unique(config, return_index=True, return_inverse=True)
        order = np.argsort(first)  # configurations in order of first appearance
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        self.labels = tuple(labels[order].tolist())
        self.index = rank[index]  # (N,) 0..C-1
        self.tensions, self.outputs = tensions, outputs
        C = len(self.labels)
        if np.all(np.isnan(outputs).reshape(N, -1), axis=1).any():
            row = int(np.flatnonzero(np.all(np.isnan(outputs), axis=1))[0])
            raise ValueError(f"StaticData: row {row} measures nothing (every output is missing)")
        self.load = None if load is None else np.asarray(load, dtype=float)
        if self.load is not None and (self.load.ndim != 2 or self.load.shape[0] != C
                                      or not np.all(np.isfinite(self.load))):
            raise ValueError(f"StaticData: load must be finite with shape (C={C}, d), got {self.load.shape}")
        if load_at is None:
            load_at = (None,) * C
        load_at = tuple(None if s is None or (isinstance(s, float) and np.isnan(s)) else float(s) for s in load_at)
        if len(load_at) != C:
            raise ValueError(f"StaticData: load_at must have one entry per configuration (C={C}), got {len(load_at)}")
        self.load_at = load_at
        if load_frame not in ("base", "sensor"):
            raise ValueError(f"StaticData: load_frame must be 'base' or 'sensor', got {load_frame!r}")
        self.load_frame = load_frame

    @property
    def num_rows(self) -> int:
        return int(self.index.shape[0])

    @property
    def num_configs(self) -> int:
        return len(self.labels)

    def check(self, model: AbstractForceModel, where: str = "calibrate") -> None:
        """Raise a ValueError naming what is wrong if this data cannot be explained
        by `model` (shapes, loads)."""
        n, size, d = model.num_actuators, model.output_space.size, model.load_dim
        if self.tensions.shape[1] != n:
            raise ValueError(f"{where}: the data has {self.tensions.shape[1]} tensions per row, the model has "
                             f"{n} actuators ({', '.join(model.actuator_names)})")
        if self.outputs.shape[1] != size:
            raise ValueError(f"{where}: the data has {self.outputs.shape[1]} outputs per row, the model measures "
                             f"{size} ({', '.join(model.output_space.coordinate_names)})")
        if self.load is not None and self.load.shape[1] != d:
            raise ValueError(f"{where}: the data's loads have {self.load.shape[1]} components, the model's load has "
                             f"{d} ({', '.join(model.load_names)})")
        if any(s is not None for s in self.load_at) and not hasattr(model, "estimating"):
            raise ValueError(f"{where}: load_at needs a model with point loads (the spatial robot); "
                             f"a {type(model).__name__} is loaded at its tip")
        if self.load_frame == "sensor" and self.load is not None and self.load.shape[1] < 2:
            raise ValueError(f"{where}: a load in the sensor frame needs a force vector, the model's load is "
                             f"{model.load_names}")

    def config_loads(self, d: int) -> np.ndarray:
        """The known load of each configuration (C, d), zeros where none."""
        return np.zeros((self.num_configs, d)) if self.load is None else self.load

    def config_mean_tensions(self) -> np.ndarray:
        """The mean measured tension of each configuration (C, n)."""
        C, n = self.num_configs, self.tensions.shape[1]
        out = np.zeros((C, n))
        np.add.at(out, self.index, self.tensions)
        return out / np.bincount(self.index, minlength=C)[:, None]
