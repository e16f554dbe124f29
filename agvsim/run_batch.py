"""Many single runs ticked in lockstep, their physics stepped together.

A :class:`RunBatch` holds N :class:`agvsim.loop.Loop` s, each a single run with its own plan,
scenario, seed and generator. One :meth:`RunBatch.tick` runs each chosen loop's tick in two
halves around the physics: :meth:`agvsim.loop.Loop.begin`'s three parts (observe, sense,
decide), each over the loops in turn, one :meth:`agvsim.plant.batch.PlantBatch.step` of every
plant at once, then
:meth:`agvsim.loop.Loop.finish` (odometry, the end). Nothing is shared between the runs but the
physics call, which steps each plant as its own :meth:`agvsim.plant.plant.Plant.step` would, so
run i of a batch is the single run of its scenario and seed, bit for bit
(``tests/test_run_batch.py``).

Runs whose worlds compile to different models (a different corridor, obstacles, clutter: what
:func:`world_key` tells apart) cannot share one physics step: the batch groups the loops by
compiled world, one :class:`~agvsim.plant.batch.PlantBatch` per group, stepped one group after
the other. A run that ends early is left out of the rows stepped from then on.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np

from agvsim.loop import Loop, Observed, Pending, Sensed, Tick
from agvsim.plant.batch import PlantBatch, default_threads
from agvsim.plant.sim import geometry_key

__all__ = ["RunBatch", "world_key"]


# Scenario fields that no compiled world depends on: the run's name, seed, length and mode, and
# the navigator (a sweep over K1 and K2 runs in one world).
_RUN_ONLY: tuple[str, ...] = (
    "name",
    "description",
    "seed",
    "duration_s",
    "mode",
    "control",
    "manual",
    "semi_automatic",
)


def world_key(loop: Loop) -> str:
    """What the loop's compiled world is made of: loops with equal keys share a physics step.

    The world's scenario as the plant compiled it, less what a run changes without compiling
    (the start pose, the lens and the on-board side: :func:`agvsim.plant.sim.geometry_key`)
    and less what is the run's alone (:data:`_RUN_ONLY`).
    """
    key = geometry_key(loop.plant.sim.scenario)
    for field in _RUN_ONLY:
        key.pop(field, None)
    return json.dumps(key, sort_keys=True, default=str)


class _Group:
    """The loops of one compiled world and their plants' batch."""

    def __init__(self, members: list[int], loops: list[Loop], threads: int) -> None:
        self.members = members  # indices into the batch's loops
        self.local = {i: j for j, i in enumerate(members)}
        self.plants = PlantBatch([loops[i].plant for i in members], threads)
        n = len(members)
        self.t_s = np.zeros(n)
        self.commands = np.zeros((n, 2))


class RunBatch:
    """N single runs ticked together (their physics stepped by compiled world).

    Args:
        loops: the runs (each built as for a single run; the batch does not own them: close
            them yourself).
        threads: physics threads of each world's :class:`~agvsim.plant.batch.PlantBatch`
            (None: one per core this process may run on).
    """

    def __init__(self, loops: Sequence[Loop], threads: int | None = None) -> None:
        self.loops = list(loops)
        self.threads = default_threads() if threads is None else max(1, int(threads))
        self._keys = [world_key(loop) for loop in self.loops]
        self._groups: list[_Group] = []
        self._group_of: dict[int, _Group] = {}
        self._regroup()

    def _regroup(self) -> None:
        """One physics batch per compiled world (in the order of their first loop)."""
        self.close()
        by_key: dict[str, list[int]] = {}
        for i, key in enumerate(self._keys):
            by_key.setdefault(key, []).append(i)
        self._groups = [_Group(members, self.loops, self.threads) for members in by_key.values()]
        self._group_of = {i: g for g in self._groups for i in g.members}

    @property
    def worlds(self) -> int:
        """How many compiled worlds (physics batches) the runs fall into."""
        return len(self._groups)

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
        # Each of Loop.begin's three parts over the runs in turn (one run's failure is that
        # run's result, not the batch's).
        seen: dict[int, Observed] = {}
        for i in rows:
            try:
                seen[i] = loops[i].observe()
            except Exception as e:
                errors[i] = e
        sensed: dict[int, Sensed] = {}
        for i, obs in seen.items():
            try:
                sensed[i] = loops[i].sense(obs)
            except Exception as e:
                errors[i] = e
        pending: dict[int, Pending] = {}
        for i, frame in sensed.items():
            try:
                command = None if commands is None else commands[i]
                pending[i] = loops[i].decide(seen[i], frame, command)
            except Exception as e:
                errors[i] = e
        encoders: dict[int, tuple[float, float]] = {}
        for group in self._groups:
            local = [j for j, i in enumerate(group.members) if i in pending]
            if not local:
                continue
            for j in local:
                p = pending[group.members[j]]
                group.t_s[j] = p.t_s
                group.commands[j] = p.command
            try:
                out = group.plants.step(np.array(local, np.intp), group.t_s, group.commands)
            except Exception as e:
                for j in local:
                    errors[group.members[j]] = e
                    del pending[group.members[j]]
                continue
            for j in local:
                encoders[group.members[j]] = (float(out[j, 0]), float(out[j, 1]))
        ticks: dict[int, Tick] = {}
        for i, p in pending.items():
            try:
                ticks[i] = self.loops[i].finish(p, encoders[i])
            except Exception as e:
                errors[i] = e
        return ticks, errors

    def reset(self, i: int, rng: np.random.Generator) -> None:
        """Starts run i again (:meth:`agvsim.loop.Loop.reset`) and gathers its plant's state.

        A reset that compiled a different world regroups the batch.
        """
        loop = self.loops[i]
        loop.reset(rng)
        key = world_key(loop)
        group = self._group_of[i]
        if key == self._keys[i] and group.plants.plants[group.local[i]] is loop.plant:
            group.plants.refresh(group.local[i])
            return
        self._keys[i] = key
        self._regroup()

    def close(self) -> None:
        """Stops the physics batches' threads (the loops stay the caller's)."""
        for group in self._groups:
            group.plants.close()
        self._groups = []
        self._group_of = {}
