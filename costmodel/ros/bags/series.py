"""Stamped poses from a bag and their interpolation at other times; the tf tree.

Times are integer nanoseconds throughout (bag and header stamps), so that a pose time that
coincides with a message stamp reads that message exactly. Between two messages a position
is interpolated linearly and an orientation by spherical linear interpolation (slerp, the
shorter way round); a time before the first or after the last message, or inside a *gap*
(two messages more than ``gap_ns`` apart), has no value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from costmodel.core.errors import FormatError


@dataclass(frozen=True)
class PoseSeries:
    """Poses of one frame over time: ``stamps`` int64 ns (strictly increasing), ``positions``
    ``[N, 3]`` m, ``quats`` ``[N, 4]`` (x, y, z, w, unit). ``name`` says where they come from
    (a topic, a tf edge) in error messages. ``static``: one pose valid at every time."""

    name: str
    stamps: np.ndarray
    positions: np.ndarray
    quats: np.ndarray
    static: bool = False

    @classmethod
    def from_samples(cls, name: str, stamps, positions, quats, *, static: bool = False) -> PoseSeries:
        """Sorted by stamp; of equal stamps the last sample is kept; samples with a non-finite
        value or a zero quaternion are dropped (a clear error when none is left)."""
        stamps = np.asarray(stamps, dtype=np.int64).ravel()
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        quats = np.asarray(quats, dtype=np.float64).reshape(-1, 4)
        norms = np.linalg.norm(quats, axis=1)
        good = np.isfinite(positions).all(axis=1) & np.isfinite(quats).all(axis=1) & (norms > 1e-9)
        if not good.any():
            raise FormatError(f"{name}: no message with a finite pose and a non-zero quaternion")
        order = np.argsort(stamps[good], kind="stable")
        stamps, positions = stamps[good][order], positions[good][order]
        quats = (quats[good] / norms[good, None])[order]
        last = np.append(stamps[1:] != stamps[:-1], True)       # the last of equal stamps
        return cls(name, stamps[last], positions[last], quats[last], static)

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    def valid(self, times: np.ndarray, gap_ns: int) -> np.ndarray:
        """Which ``times`` (ns) have a value: inside the series and not inside a gap."""
        times = np.asarray(times, dtype=np.int64)
        if self.static:
            return np.ones(times.shape, dtype=bool)
        inside = (times >= self.stamps[0]) & (times <= self.stamps[-1])
        if len(self) == 1:
            return inside
        after = np.searchsorted(self.stamps, times, side="left")     # first stamp at or after
        on_stamp = self.stamps[np.minimum(after, len(self) - 1)] == times
        bracket = np.clip(after, 1, len(self) - 1)
        return inside & (on_stamp | (self.stamps[bracket] - self.stamps[bracket - 1] <= gap_ns))

    def at(self, times: np.ndarray) -> tuple[np.ndarray, Rotation]:
        """Positions ``[M, 3]`` and rotations at ``times`` (ns), clamped to the series' ends
        (check :meth:`valid` first)."""
        times = np.asarray(times, dtype=np.int64)
        if self.static or len(self) == 1:
            return (np.repeat(self.positions[:1], times.size, axis=0),
                    Rotation.from_quat(np.repeat(self.quats[:1], times.size, axis=0)))
        # relative seconds keep the float interpolation exact at the stamps
        base = self.stamps[0]
        known = (self.stamps - base) * 1e-9
        wanted = np.clip((times - base) * 1e-9, known[0], known[-1])
        positions = np.stack([np.interp(wanted, known, self.positions[:, k]) for k in range(3)], axis=1)
        rotations = Slerp(known, Rotation.from_quat(self.quats))(wanted)
        return positions, rotations


class TfTree:
    """The transforms of a bag's tf topics: ``parent → child`` edges, each a :class:`PoseSeries`
    of the child frame in the parent's (translation, rotation), static or stamped."""

    def __init__(self) -> None:
        self._samples: dict[str, tuple[str, bool, list, list, list]] = {}
        self._edges: dict[str, tuple[str, PoseSeries]] | None = None

    def add(self, parent: str, child: str, stamp_ns: int, translation, rotation, *, static: bool) -> None:
        """One ``geometry_msgs/TransformStamped``: ``child`` in ``parent`` at ``stamp_ns``."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        entry = self._samples.setdefault(child, (parent, static, [], [], []))
        if entry[0] != parent:
            raise FormatError(f"tf: frame {child!r} has two parents, {entry[0]!r} and {parent!r}")
        entry[2].append(stamp_ns)
        entry[3].append(translation)
        entry[4].append(rotation)
        self._edges = None

    @property
    def frames(self) -> set[str]:
        """Every frame named by a transform."""
        return set(self._samples) | {entry[0] for entry in self._samples.values()}

    def _edge(self, child: str) -> tuple[str, PoseSeries] | None:
        if self._edges is None:
            self._edges = {}
            for name, (parent, static, stamps, translations, rotations) in self._samples.items():
                series = PoseSeries.from_samples(f"tf {parent} -> {name}", stamps, translations, rotations,
                                                 static=static)
                self._edges[name] = (parent, series)
        return self._edges.get(child)

    def _to_root(self, frame: str) -> list[str]:
        chain = [frame]
        while (edge := self._edge(chain[-1])) is not None:
            if edge[0] in chain:
                raise FormatError(f"tf: the frames {' -> '.join(chain)} form a loop")
            chain.append(edge[0])
        return chain

    def connects(self, target: str, source: str) -> bool:
        """Whether the tree links frames ``target`` and ``source``."""
        target, source = target.lstrip("/"), source.lstrip("/")
        return target == source or self._to_root(target)[-1] == self._to_root(source)[-1]

    def span(self, target: str, source: str) -> tuple[int, int] | None:
        """``(first, last)`` stamp (ns) at which every stamped transform between ``target``
        and ``source`` has a value; None when all of them are static."""
        chains = self._to_root(target.lstrip("/")), self._to_root(source.lstrip("/"))
        stamped = [self._edge(child)[1] for chain in chains for child in chain[:-1]]
        stamped = [series for series in stamped if not series.static]
        if not stamped:
            return None
        return max(int(s.stamps[0]) for s in stamped), min(int(s.stamps[-1]) for s in stamped)

    def lookup(self, target: str, source: str, times: np.ndarray, gap_ns: int
               ) -> tuple[np.ndarray, Rotation, np.ndarray]:
        """``source``'s pose in ``target`` at ``times`` (ns): positions ``[M, 3]``, rotations
        and the mask of times at which every stamped transform on the way has a value."""
        target, source = target.lstrip("/"), source.lstrip("/")
        times = np.asarray(times, dtype=np.int64)
        up_target, up_source = self._to_root(target), self._to_root(source)
        if up_target[-1] != up_source[-1]:
            raise FormatError(f"tf does not connect frames {target!r} and {source!r} "
                              f"(known frames: {', '.join(sorted(self.frames)) or 'none'})")
        p_t, r_t, ok_t = self._compose(up_target, times, gap_ns)
        p_s, r_s, ok_s = self._compose(up_source, times, gap_ns)
        inverse = r_t.inv()
        return inverse.apply(p_s - p_t), inverse * r_s, ok_t & ok_s

    def _compose(self, chain: list[str], times: np.ndarray, gap_ns: int) -> tuple[np.ndarray, Rotation, np.ndarray]:
        """``chain[0]``'s pose in the root ``chain[-1]``."""
        position = np.zeros((times.size, 3))
        rotation = Rotation.identity(times.size)
        valid = np.ones(times.size, dtype=bool)
        for child in chain[:-1]:
            _, series = self._edge(child)
            edge_p, edge_r = series.at(times)
            valid &= series.valid(times, gap_ns)
            # parent_T_frame = parent_T_child ∘ child_T_frame
            position = edge_r.apply(position) + edge_p
            rotation = edge_r * rotation
        return position, rotation, valid
