"""Checkpoints: everything the time loop needs to continue bit for bit, saved atomically and
loaded back."""
from __future__ import annotations

import numpy as np

from solver.integrators import Derivatives, OdeState


class Checkpoints:
    """``Simulation``'s checkpoints (a mixin: it reads the simulation's fields)."""

    def save_checkpoint(self, path, extra=None):
        """Everything the time loop needs to continue bit for bit (state, masses, particle
        order, neighbour list and ghost sources), written atomically (temp file + rename)."""
        import json
        import os
        import tempfile

        y = self.state
        arrays = {"pos": y.pos, "vel": y.vel, "mass": self.mass, "ids": self.ids, "nbr": self.nbr,
                  "count": self.count, "pos_at_build": self._pos_at_build}
        if y.q is not None:
            arrays["q"] = y.q
        if self._grad_rho_lagged is not None:
            arrays["grad_rho_lagged"] = self._grad_rho_lagged
        for k, idx in enumerate(self._ghost_sources):
            arrays[f"ghost_sources_{k}"] = idx
        d = self._integrator_cache.get("d")
        if d is not None:
            arrays["cache_acc"] = d.acc
            if d.dq is not None:
                arrays["cache_dq"] = d.dq
        cache_powers = (d.visc_power, d.diff_power) if d is not None else None
        meta = {"time": self.time, "step_count": self.step_count, "dt": self.dt, "e_visc": y.e_visc,
                "cache_powers": cache_powers,
                "e_diff": y.e_diff, "n_ghost_walls": len(self._ghost_sources), "n": self.n,
                "scheme": self.scheme.name, "n_rebuilds": self.n_rebuilds,
                # the reordering schedule: a resumed run must reorder at the same steps
                "rebuilds_at_reorder": self._rebuilds_at_reorder, "extra": extra or {}}
        path = os.fspath(path)
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), suffix=".tmp.npz")
        os.close(fd)
        np.savez(tmp, meta=np.array(json.dumps(meta)), **arrays)
        os.replace(tmp, path)

    def load_checkpoint(self, path):
        """Restore a checkpoint of the same configuration; returns its ``extra`` payload."""
        import json

        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta["n"] != self.n or meta["scheme"] != self.scheme.name:
                raise ValueError(f"checkpoint {path}: made by a different configuration "
                                 f"(n={meta['n']}, scheme {meta['scheme']})")
            if meta["dt"] != self.dt:  # the step is the configuration's: never the checkpoint's
                raise ValueError(f"checkpoint {path}: made with the time step {meta['dt']!r}, this "
                                 f"configuration's is {self.dt!r} (a different configuration, or a "
                                 f"checkpoint from before output times stopped changing the step)")
            q = z["q"].copy() if "q" in z else None
            self.state = OdeState(z["pos"].copy(), z["vel"].copy(), q, meta["e_visc"], meta["e_diff"])
            self.mass = z["mass"].copy()
            self.ids = z["ids"].copy()
            self.nbr = z["nbr"].copy()
            self.count = z["count"].copy()
            self._max_nbr = self.nbr.shape[1]
            self._pos_at_build = z["pos_at_build"].copy()
            self._ghost_sources = [z[f"ghost_sources_{k}"].copy() for k in range(meta["n_ghost_walls"])]
            self._grad_rho_lagged = z["grad_rho_lagged"].copy() if "grad_rho_lagged" in z else None
            self._integrator_cache = {}
            if meta.get("cache_powers") is not None:
                self._integrator_cache["d"] = Derivatives(
                    z["cache_acc"].copy(), z["cache_dq"].copy() if "cache_dq" in z else None,
                    *meta["cache_powers"])
        self.time, self.step_count = meta["time"], meta["step_count"]
        self.n_rebuilds = meta["n_rebuilds"]
        self._rebuilds_at_reorder = meta.get("rebuilds_at_reorder", 0)
        return meta["extra"]
