"""The tip the physics model predicts for cable commands, and how it moves with the parameters.

For a robot at rest, the model's tip follows from the commands alone: the drive turns each
command into servo targets (:mod:`.drive`), the chain settles where its energy is least
(:mod:`.chain`), and the tracker sees the last disk's centre in its own frame,
``R tip + base_position``. :class:`Predictor` does this for a set of samples and a vector
of parameter values (:mod:`.parameters`), and gives the derivatives a least-squares fit
needs without settling the chain once per parameter: at rest the energy's gradient g
vanishes, so a parameter p moves the rest pose by ``dtheta/dp = -H^-1 dg/dp`` (H the
Hessian), where ``dg/dp`` is a difference of gradients at the same pose (implicit
differentiation). The predicted tip is quasi-static: right for motions slow against the
robot's own vibration (the excitation's).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from contiplan.io.scenario import Scenario
from contiplan.sim.calibration.chain import Chain, Rest, forces, newton_solve, pose, settle
from contiplan.sim.calibration.drive import holding_tensions, servo_targets
from contiplan.sim.calibration.parameters import Candidate, Parameter, candidate

#: Samples settled together (memory grows with them).
BATCH = 800
#: Step of the differences in parameter space, as a fraction of each parameter's scale.
DIFFERENCE = 1e-3
#: The parameters that move the tip at the same joint angles (the chain's lengths).
GEOMETRIC = ("segment_lengths", "disk_half_spacing")
#: The parameters that change the holding tensions of the drive (the others do not).
HOLDING = ("segment_lengths", "disk_half_spacing", "cable_radius", "hole_turn",
           "bending_stiffness", "pretension")  # fmt: skip


@dataclass(frozen=True)
class Samples:
    """The commands a prediction is made for.

    Attributes:
        changes: commanded cable-length changes [mm], shape (S, nN).
        angles: the configuration each command was made for, shape (S, dof).
    """

    changes: NDArray[np.float64]
    angles: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.changes)

    def take(self, rows: NDArray[np.int64]) -> Samples:
        """The samples of ``rows``."""
        return Samples(self.changes[rows], self.angles[rows])


class Predictor:
    """Predicted tips [mm] in the tracker's frame for samples, as functions of the values of
    ``fitted`` parameters (the others as in the scenario)."""

    def __init__(self, scenario: Scenario, fitted: Sequence[Parameter], samples: Samples,
                 softness: float = 0.0):  # fmt: skip
        self.scenario = scenario
        self.softness = softness
        self.fitted = tuple(fitted)
        self.samples = samples
        self._lift = scenario.robot.insertion_of(samples.angles)
        self._rest: tuple[NDArray, list[Rest], Candidate, Chain] | None = None
        self._start: NDArray[np.float64] | None = None

    def forget(self) -> None:
        """Settle the next prediction from the commanded configurations again (not from
        the last rest poses)."""
        self._rest, self._start = None, None

    def _chain(self, made: Candidate) -> Chain:
        """The chain of a candidate robot, its slack edges as soft as the predictor's."""
        return replace(Chain.of(made.robot, made.options), softness=self.softness)

    def _batches(self) -> list[slice]:
        n = len(self.samples)
        return [slice(a, min(a + BATCH, n)) for a in range(0, n, BATCH)]

    def settle(self, values: NDArray) -> tuple[list[Rest], Candidate, Chain]:
        """The chain at rest for every sample with these parameter values (cached)."""
        values = np.asarray(values, dtype=float)
        if self._rest is not None and np.array_equal(self._rest[0], values):
            return self._rest[1], self._rest[2], self._rest[3]
        made = candidate(self.scenario, self.fitted, values)
        chain = self._chain(made)
        targets = servo_targets(chain, self.samples.changes, self.samples.angles)
        if self._start is None:
            self._start = chain.free_angles(self.samples.angles)
        rests = [settle(chain, targets[b], self._start[b], self._lift[b])
                 for b in self._batches()]  # fmt: skip
        self._start = np.concatenate([r.theta for r in rests])
        self._rest = (values.copy(), rests, made, chain)
        return rests, made, chain

    def tips(self, values: NDArray) -> NDArray[np.float64]:
        """The predicted tips [mm] in the tracker's frame, shape (S, 3)."""
        rests, made, chain = self.settle(values)
        base = np.concatenate([pose(chain, r.theta, self._lift[b]).origins[:, -1]
                               for r, b in zip(rests, self._batches(), strict=True)])  # fmt: skip
        return made.frame.to_measuring(base)

    def base_tips(self, values: NDArray) -> NDArray[np.float64]:
        """The predicted tips [mm] in the robot's base frame, shape (S, 3)."""
        rests, _, chain = self.settle(values)
        return np.concatenate([pose(chain, r.theta, self._lift[b]).origins[:, -1]
                               for r, b in zip(rests, self._batches(), strict=True)])  # fmt: skip

    def jacobian(self, values: NDArray) -> NDArray[np.float64]:
        """d(predicted tip)/d(parameter) [mm per unit], shape (S, 3, P), by implicit
        differentiation of the rest pose (module docstring) and differences of the
        gradient, the geometry and the tracker's frame at that pose."""
        values = np.asarray(values, dtype=float)
        rests, made, chain = self.settle(values)
        samples, batches = self.samples, self._batches()
        out = np.zeros((len(samples), 3, len(self.fitted)))
        rotation = made.frame.rotation
        theta = np.concatenate([r.theta for r in rests])
        posed = [pose(chain, r.theta, self._lift[b]) for r, b in zip(rests, batches, strict=True)]
        base = np.concatenate([p.origins[:, -1] for p in posed])
        along = [tip_jacobian(chain, p) for p in posed]  # (S, 3, f)
        holding = holding_tensions(chain, samples.angles)
        changes = np.zeros((len(samples), len(theta[0]), len(self.fitted)))
        for k, parameter in enumerate(self.fitted):
            h = DIFFERENCE * parameter.scale
            step = values.copy()
            step[k] += h
            moved = candidate(self.scenario, self.fitted, step)
            shifted = moved.frame.to_measuring(base) - made.frame.to_measuring(base)
            out[:, :, k] = shifted / h  # the tracker's frame, at the same tip
            if not parameter.moves_chain:
                continue
            other = self._chain(moved)
            key = parameter.name.partition(".")[2].partition("[")[0]
            held = holding_tensions(other, samples.angles) if key in HOLDING else holding
            targets = servo_targets(other, samples.changes, samples.angles, held)
            geometric = key in GEOMETRIC
            for r, b, p in zip(rests, batches, posed, strict=True):
                then = forces(other, theta[b], targets[b], self._lift[b], hessian=False)
                changes[b, :, k] = (then.gradient - r.forces.gradient) / h
                if geometric:  # the chain's own lengths move the tip at the same angles
                    again = pose(other, theta[b], self._lift[b]).origins[:, -1]
                    out[b, :, k] += (again - p.origins[:, -1]) / h @ rotation.T
        for r, b, a in zip(rests, batches, along, strict=True):
            dtheta = -newton_solve(r.forces.hessian, changes[b])  # type: ignore[arg-type]
            out[b] += np.einsum("ij,sjk->sik", rotation, a @ dtheta)
        return out


def tip_jacobian(chain: Chain, posed: object) -> NDArray[np.float64]:
    """d(tip)/d(free coordinates) [mm/rad], shape (S, 3, f): each hinge turns the tip about
    its axis through its joint's centre."""
    from contiplan.sim.calibration.chain import Pose

    assert isinstance(posed, Pose)
    samples = len(posed.origins)
    lever = posed.origins[:, -1, None, None, None, :] - posed.centres[:, :, :, None, :]
    moved = np.cross(posed.axes, lever).reshape(samples, -1, 3)  # (S, H, 3)
    return np.transpose(moved, (0, 2, 1)) @ chain.expand
