"""Many single runs ticked in lockstep: the one engine of every batch (the tools, the envs).

A :class:`RunBatch` holds N :class:`agvsim.loop.Loop` s, each a single run with its own plan,
scenario, seed and generator. What the runs share is only where their numbers are computed:

- the on-board computers are rows of one on-board core
  (:class:`agvsim.perception.onboard_core.OnboardCore`: each run's link, dead reckoning, EKF and
  perception state), moved there from each loop (:meth:`RunBatch.load`);
- the analytic sensors are rows of each world's sensor rows, and a tick's frames are worked out
  in one compiled call (:meth:`agvsim.plant.batch.PlantBatch.capture`), then go through
  perception over rows as they are, in CSR form (:func:`agvsim.onboard.perceive_detections`:
  one compiled call for the trusted rows; a frame's candidates and truth are made only where
  its output is);
- the physics is one :class:`~agvsim.plant.batch.PlantBatch` per compiled world (``mujoco.batch``
  on native threads).

Every computation of a run reads and writes that run's rows only, in the single run's order,
so run i of a batch is the single run of its scenario and seed, bit for bit
(``tests/test_run_batch.py``, ``tests/test_envs_batched.py``).

Two ways to tick:

- :meth:`RunBatch.tick` gives each run's :class:`~agvsim.loop.Tick` (``agvsim run``'s batches,
  sweeps, tune, budget, ``GainTuning-v0``): each run's faults, then its truth, path errors and
  range readings over each world's rows (:meth:`RunBatch._observe`), the frames over the rows, then
  :meth:`Loop.decide`, the physics, :meth:`Loop.finish`.
- :meth:`RunBatch.step` gives (N,) arrays (:class:`BatchTick`) for commands from outside (the
  vector ``Corridor-v0``): the ground truth, the path errors, the on-board decisions, the odometry
  and the ends all over the rows, no per-run records.

Runs whose models lay out MjData differently (obstacles, another number of beacons: what
:func:`world_key` tells apart) cannot share one physics step: the batch groups the loops by
it, one physics batch after the other.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from agvsim.control.path import PathErrors
from agvsim.loop import (
    GOAL_TOLERANCE_M,
    Loop,
    Observed,
    Pending,
    Sensed,
    Tick,
    end_of_run,
    may_touch,
    perceive_frames,
)
from agvsim.perception.onboard_core import OnboardCore
from agvsim.plant.batch import PlantBatch, default_threads
from agvsim.plant.sensor_kernels import Frames
from agvsim.records import End

__all__ = ["BatchTick", "RunBatch", "world_key"]


# The model sizes that size MjData's arrays (textures, materials, meshes, names and the like
# are the model's alone).
_DATA_SIZES = (
    "nq", "nv", "nu", "na", "nbody", "nbvh", "nbvhdynamic", "njnt", "ngeom", "nsite", "ncam",
    "nlight", "nflex", "nflexvert", "nflexedge", "nflexelem", "ntendon", "nwrap", "nsensor",
    "nsensordata", "nmocap", "nuserdata", "nplugin", "npluginstate", "neq", "nD", "nB", "nC",
    "nM", "nJmom", "nJten", "nhistory", "ntree",
)  # fmt: skip


def world_key(loop: Loop) -> tuple:
    """What runs must share to share a physics step: their MjData's layout and their timing.

    ``mujoco.batch`` steps each run on its own model, so models compiled from different
    scenarios (other corridors, drawn lights, colours, textures, clutter) share a batch as long
    as they lay out MjData alike (:meth:`mujoco.batch.Batch.set_models`); the physics batch
    also needs one timing (:class:`agvsim.plant.physics.PhysicsBatch`).
    """
    sim = loop.plant.sim
    m, d = sim.model, sim._data
    sizes = tuple(getattr(m, name) for name in _DATA_SIZES)
    layout = (*sizes, d.nbuffer, d.narena)
    return layout, sim.profile.per_tick, sim.steps_per_control, sim.drive_steps_per_physics


@dataclass(frozen=True)
class BatchTick:
    """One :meth:`RunBatch.step` of N runs (rows that did not tick hold stale values).

    Attributes:
        t_s: (N,) each run's time at the tick.
        s_m, cross_track_m, heading_err_rad: (N,) the ground truth's path errors at the tick.
        estimate: (N, 3) the on-board estimate at the tick; rows without one: ``has_estimate``.
        has_estimate: (N,) bool.
        odometry: (N, 2) the encoders' readings of the previous period.
        lost: (N,) bool, the localisation timeout held the AGV (status ``localisation_lost``).
        ends: run → why it ends at this tick (:func:`agvsim.loop.end_of_run`), for the runs
            that do.
    """

    t_s: np.ndarray
    s_m: np.ndarray
    cross_track_m: np.ndarray
    heading_err_rad: np.ndarray
    estimate: np.ndarray
    has_estimate: np.ndarray
    odometry: np.ndarray
    lost: np.ndarray
    ends: dict[int, End]


class _Group:
    """The loops of one compiled world and their plants' batch."""

    def __init__(self, members: list[int], loops: list[Loop], threads: int) -> None:
        self.members = np.array(members, np.int64)  # indices into the batch's loops
        self.local = {i: j for j, i in enumerate(members)}
        self.plants = PlantBatch([loops[i].plant for i in members], threads)
        n = len(members)
        self.t_s = np.zeros(n)
        self.commands = np.zeros((n, 2))


class RunBatch:
    """N single runs ticked together (module docstring).

    Args:
        loops: the runs (each built as for a single run; the batch does not own them: close
            them yourself). Their on-board computers move onto the batch's core.
        threads: physics threads of each world's :class:`~agvsim.plant.batch.PlantBatch`
            (None: one per core this process may run on).
    """

    def __init__(self, loops: Sequence[Loop], threads: int | None = None) -> None:
        self.loops = list(loops)
        self.n = n = len(self.loops)
        self.threads = default_threads() if threads is None else max(1, int(threads))
        self.core = OnboardCore(n)
        self.k = np.zeros(n, np.int64)  # each run's ticks (step's clock)
        self.relocalisations = np.zeros(n, np.int64)  # step's count, per run
        self._faulty = np.zeros(n, bool)  # runs whose faults need a look every tick
        self._paths: list[bytes] = [b""] * n  # each run's path, as its waypoints' bytes
        self._keys: list[tuple] = [world_key(loop) for loop in self.loops]
        self._groups: list[_Group] = []
        self._group_of: dict[int, _Group] = {}
        self._regroup()
        for i in range(n):
            self._board(i)

    def _regroup(self) -> None:
        """One physics batch per compiled world (in the order of their first loop)."""
        self._close_groups()
        by_key: dict[tuple, list[int]] = {}
        for i, key in enumerate(self._keys):
            by_key.setdefault(key, []).append(i)
        self._groups = [_Group(members, self.loops, self.threads) for members in by_key.values()]
        self._group_of = {i: g for g in self._groups for i in g.members.tolist()}

    def _board(self, i: int) -> None:
        """Run ``i``'s on-board computer onto the core's row ``i``; its clock and faults."""
        loop = self.loops[i]
        loop.onboard.move_to(self.core, i)
        self.k[i] = loop.ticks
        self._faulty[i] = bool(loop.plant.faults.faults)
        self._paths[i] = loop.path.waypoints.tobytes()  # runs of one path: one errors_many

    @property
    def worlds(self) -> int:
        """How many compiled worlds (physics batches) the runs fall into."""
        return len(self._groups)

    @property
    def plant_batches(self) -> list[PlantBatch]:
        """Each compiled world's plants (in the order of their first run)."""
        return [group.plants for group in self._groups]

    # --- runs started again ------------------------------------------------------------------

    def load(self, i: int) -> None:
        """Run ``i`` was started again (or ticked) outside the batch: the batch takes it back.

        Its on-board computer moves onto the core; a world compiled anew regroups the batch.
        """
        loop = self.loops[i]
        key = world_key(loop)
        group = self._group_of[i]
        if key == self._keys[i] and group.plants.plants[group.local[i]] is loop.plant:
            group.plants.refresh(group.local[i])
        else:
            self._keys[i] = key
            self._regroup()
        self._board(i)

    def reset(self, i: int, rng: np.random.Generator) -> None:
        """Starts run i again (:meth:`agvsim.loop.Loop.reset`) and takes it back (:meth:`load`)."""
        self.loops[i].reset(rng)
        self.load(i)

    # --- the frames of a tick --------------------------------------------------------------

    def _frames(
        self,
        rows: list[int],
        t_s: list[float],
        exposure_s: list[float],
        outputs: bool,
        scores: bool,
        qpos: dict[int, np.ndarray] | None = None,
    ) -> tuple[dict[int, Sensed], dict[int, Exception]]:
        """The frames due at the runs' ticks, through their perception: :meth:`Loop.sense` of each.

        The analytic sensors' frames of each world in one call, then perception over the rows
        of all of them; the other sensors' frames run by themselves.

        Args:
            rows: the runs.
            t_s: each one's tick time.
            exposure_s: each one's simulated time now (its frame's exposure).
            outputs: build each frame's capture and perception output (a :class:`Tick`'s);
                else only what the batch's arrays need (whether the frame relocalised).
            scores: give each frame's score (the runs that score read it).
            qpos: each world's free-joint qpos (:meth:`PhysicsBatch.free_qpos`), by the
                group's index, when the caller has gathered it this tick.

        Returns:
            (sensed, errors): each run's frame, or the exception its frame raised.
        """
        loops = self.loops
        sensed: dict[int, Sensed] = {}
        errors: dict[int, Exception] = {}
        when = dict(zip(rows, zip(t_s, exposure_s, strict=True), strict=True))
        runs: list[int] = []  # the analytic frames' runs, and their stamps, worlds' frames
        stamps: list[float] = []
        worlds: list[Frames] = []
        for g, group in enumerate(self._groups):
            local = []
            for i in rows:
                if self._group_of[i] is not group:
                    continue
                if loops[i].info.sensor == "analytic":
                    local.append(group.local[i])
                    continue
                try:  # another sensor (or none): the run's own frame
                    sensed[i] = loops[i].sense(*when[i])
                except Exception as e:
                    errors[i] = e
            if not local:
                continue
            physics = group.plants.physics
            q = qpos[g] if qpos is not None else physics.free_qpos()
            cam_xpos, cam_xmat = physics.camera_poses(q)
            members = group.members[local].tolist()
            got, got_stamps, frames, dropped = group.plants.capture(
                local,
                [when[i][0] for i in members],
                [when[i][1] for i in members],
                cam_xmat,
                cam_xpos,
            )
            for j in dropped:
                sensed[int(group.members[j])] = Sensed(None, None, False, True)
            if got:
                assert frames is not None
                worlds.append(frames)
                runs += group.members[got].tolist()
                stamps += got_stamps
        if runs:
            computers = [loops[i].onboard for i in runs]
            delays = [loops[i].plant.link_delay_s(when[i][1]) for i in runs]
            perceived, failed = perceive_frames(computers, stamps, worlds, delays, outputs, scores)
            for m, i in enumerate(runs):  # a singular fix fails its run only
                if m in failed:
                    errors[i] = failed[m]
                else:
                    sensed[i] = cast(Sensed, perceived[m])
        for i in rows:
            if i not in sensed and i not in errors:
                sensed[i] = Sensed(None, None, False, False)
        return sensed, errors

    # --- a tick of each run, as its Tick -------------------------------------------------------

    def tick(
        self,
        rows: Sequence[int],
        commands: Sequence[tuple[float, float] | None] | None = None,
    ) -> tuple[dict[int, Tick], dict[int, Exception]]:
        """One tick of each run in ``rows`` (as each loop's :meth:`~agvsim.loop.Loop.tick`).

        Args:
            rows: the runs to tick (the others are left as they are).
            commands: per run of the batch (indexed like the loops), the command for
                :meth:`~agvsim.loop.Loop.tick`, or None for all: the on-board computer decides.

        Returns:
            (ticks, errors): each row's tick, or the exception its tick raised (a run that
            raised is in a state of its own: tick it no more). A physics step that raises
            fails every row of its world at that tick.
        """
        loops = self.loops
        errors: dict[int, Exception] = {}
        # Loop.begin's three parts, each over the runs in turn (one run's failure is that
        # run's result, not the batch's); the truth, path errors and range readings over each
        # world's rows at once.
        seen, ranges, qpos = self._observe(rows, errors)
        ids = list(seen)
        sensed, failed = self._frames(
            ids,
            [seen[i].t_s for i in ids],
            [seen[i].state.t_s for i in ids],
            any(loops[i].frames for i in ids),
            any(loops[i].score for i in ids),
            qpos,
        )
        errors.update(failed)
        pending: dict[int, Pending] = {}
        for i in ids:
            if i in failed:
                continue
            try:
                command = None if commands is None else commands[i]
                pending[i] = loops[i].decide(seen[i], sensed[i], command, ranges[i])
            except Exception as e:
                errors[i] = e
        encoders: dict[int, tuple[float, float]] = {}
        for group in self._groups:
            local = [j for j, i in enumerate(group.members.tolist()) if i in pending]
            if not local:
                continue
            for j in local:
                p = pending[int(group.members[j])]
                group.t_s[j] = p.t_s
                group.commands[j] = p.command
            try:
                out = group.plants.step(np.array(local, np.intp), group.t_s, group.commands)
            except Exception as e:
                for j in local:
                    i = int(group.members[j])
                    errors[i] = e
                    del pending[i]
                continue
            for j in local:
                encoders[int(group.members[j])] = (float(out[j, 0]), float(out[j, 1]))
        ticks: dict[int, Tick] = {}
        for i, p in pending.items():
            try:
                ticks[i] = loops[i].finish(p, encoders[i])
                self.k[i] = loops[i].ticks
            except Exception as e:
                errors[i] = e
        return ticks, errors

    def _observe(
        self, rows: Sequence[int], errors: dict[int, Exception]
    ) -> tuple[dict[int, Observed], dict[int, np.ndarray], dict[int, np.ndarray]]:
        """:meth:`Loop.observe` of each run, and its range sensors' readings now.

        Each run's faults in force first (:meth:`Loop.begin_faults`), then each world's truth
        (:meth:`PhysicsBatch.states`), path errors (``Path.errors_many`` of the runs of one path,
        bit for bit :meth:`Path.errors`) and range readings (:meth:`PhysicsBatch.ranges`) over
        its rows.

        Returns:
            (seen, ranges, qpos): each run's :class:`Observed` and readings (a run that raised
            is in ``errors``), and each world's free-joint qpos, by the group's index.
        """
        loops = self.loops
        t_s: dict[int, float] = {}
        for i in rows:
            try:
                t_s[i] = loops[i].begin_faults() if self._faulty[i] else loops[i].time_s
            except Exception as e:
                errors[i] = e
        seen: dict[int, Observed] = {}
        ranges: dict[int, np.ndarray] = {}
        qpos: dict[int, np.ndarray] = {}
        for g, group in enumerate(self._groups):
            members = [i for i in group.members.tolist() if i in t_s]
            if not members:
                continue
            physics = group.plants.physics
            local = np.array([group.local[i] for i in members], np.intp)
            qpos[g] = q = physics.free_qpos()
            states = physics.states(local, q)
            read = physics.ranges(local)
            by_path: dict[bytes, list[int]] = {}
            for k, i in enumerate(members):
                by_path.setdefault(self._paths[i], []).append(k)
            for ks in by_path.values():
                path = loops[members[ks[0]]].path
                poses = np.array([(states[k].x_m, states[k].y_m, states[k].yaw_rad) for k in ks])
                s, cross, heading = (a.tolist() for a in path.errors_many(poses))
                for j, k in enumerate(ks):
                    i = members[k]
                    errs = PathErrors(s_m=s[j], cross_track_m=cross[j], heading_err_rad=heading[j])
                    seen[i] = Observed(t_s[i], states[k], errs)
                    ranges[i] = read[k]
        return seen, ranges, qpos

    # --- a tick of each run, as arrays -----------------------------------------------------------

    def step(self, rows: np.ndarray, commands: np.ndarray) -> BatchTick:
        """One tick of the runs ``rows`` with commands from outside, as (N,) arrays.

        Each run as :meth:`agvsim.loop.Loop.tick` with an external command (the localisation
        timeout holds it still), of runs of one plan (the vector env's).

        Args:
            rows: (N,) bool, the runs that tick (the others hold still and are left as they are).
            commands: (N, 2) track-speed commands.
        """
        loops, core, n = self.loops, self.core, self.n
        first = loops[0]
        period, bounds = first.period, first.bounds
        t = self.k * period
        idx = np.flatnonzero(rows)
        for i in idx[self._faulty[idx]].tolist():  # the faults in force (and kidnaps) first
            for left_m, yaw_rad in loops[i].plant.begin_tick(float(t[i])):
                loops[i].onboard.kidnap(left_m, yaw_rad)
        # The ground truth at once, MuJoCo's numbers (no run's MjData fetched for it).
        truth = np.zeros((n, 5))
        qpos = {}  # each world's, gathered once for the truth and the cameras
        for g, group in enumerate(self._groups):
            local = np.flatnonzero(rows[group.members])
            if len(local):
                physics = group.plants.physics
                qpos[g] = physics.free_qpos()
                truth[group.members[local]] = physics.truth(local, qpos[g])
        s, cross, heading = np.zeros(n), np.zeros(n), np.zeros(n)
        s[idx], cross[idx], heading[idx] = first.path.errors_many(truth[idx, 1:4])
        ids = idx.tolist()
        sensed, errors = self._frames(
            ids, t[idx].tolist(), truth[idx, 0].tolist(), outputs=False, scores=False, qpos=qpos
        )
        if errors:
            raise next(iter(errors.values()))
        for i in ids:
            self.relocalisations[i] += sensed[i].relocalised
        out = core.decide_rows(idx, t)
        estimate, has = out[:, :3].copy(), out[:, 3] > 0.0
        lost = out[:, 5] > first.onboard.localisation_timeout + 1e-9
        odometry = core.f[:, 10:12].copy()  # onboard_core's last reading
        command = np.where(lost[:, None], 0.0, commands)
        encoders = np.zeros((n, 2))
        for group in self._groups:
            local = np.flatnonzero(rows[group.members])
            if len(local):
                m = group.members
                encoders[m[local]] = group.plants.step(local, t[m], command[m])[local]
        self.k += rows
        core.odometry_rows(idx, self.k * period, encoders, True)
        ends = self._ends(idx, truth[idx], s[idx], bounds)
        return BatchTick(t, s, cross, heading, estimate, has, odometry, lost, ends)

    def _ends(self, idx: np.ndarray, truth: np.ndarray, s: np.ndarray, bounds) -> dict[int, End]:
        """The runs that end at this tick: :func:`agvsim.loop.end_of_run` of each run that may.

        Which may: the loop's contact rule (:func:`agvsim.loop.may_touch`), and a margin around
        the goal and the last tick, pick them (a handful of rows, or none); the rule decides.

        Args:
            idx: (M,) the runs that ticked.
            truth: (M, 5) their ground truth before the step (:meth:`PhysicsBatch.truth`).
            s: (M,) their arc lengths then.
            bounds: their plan's bounds.
        """
        sim = self.loops[0].plant.sim
        x, y = truth[:, 1], truth[:, 2]
        near = may_touch(bounds, sim.wall_reach_m, x, y) | sim.touches_anywhere
        k = self.k[idx]
        may = (
            near | (bounds.path_length_m - s < GOAL_TOLERANCE_M + 0.05) | (k - 1 >= bounds.n_ticks)
        )
        ends = {}
        for j in np.flatnonzero(may).tolist():
            i = int(idx[j])
            contact = self.loops[i].plant.blocking_contact() if near[j] else None
            xj, yj, speed = float(x[j]), float(y[j]), float(truth[j, 4])
            end = end_of_run(
                bounds, contact, xj, yj, float(s[j]), "external", speed, True, int(k[j])
            )
            if end is not None:
                ends[i] = end
        return ends

    # --- the end ---------------------------------------------------------------------------

    def _close_groups(self) -> None:
        for group in self._groups:
            group.plants.close()
        self._groups = []
        self._group_of = {}

    def close(self) -> None:
        """Stops the physics batches' threads (the loops stay the caller's)."""
        self._close_groups()
