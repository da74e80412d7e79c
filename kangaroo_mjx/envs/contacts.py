"""Contact flags of the Kangaroo, from MJX data or plain MuJoCo data alike.

``ContactSensor`` resolves, once per model, which contact slots pair a sole with the floor,
another geom with the floor, or a left-leg geom with a right-leg geom (thigh, shank, ankle
cap, sole); a tick then reduces the slots' distances to ``ContactFlags``. A slot counts as in
contact at ``dist <= 0``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

# mjx through robot, which keeps MJX's import notes off stdout
from kangaroo_mjx.robot import SIDES, mjx


class ContactFlags(NamedTuple):
    """foot: [2] bool (left, right) sole on the floor; floor_nonfoot: [] bool another geom on
    the floor; self_collision: [] bool a left-leg geom touching a right-leg geom."""

    foot: jax.Array
    floor_nonfoot: jax.Array
    self_collision: jax.Array


class ContactSensor:
    """Contact flags from MJX data (static slot masks resolved once) or plain MuJoCo data."""

    def __init__(self, mx: mjx.Model, info):
        # The contact slots (geom pairs) are fixed per model; collision fills them in. MJX 3.17
        # deprecates ``Data.contact`` and its own warning names ``data._impl.contact`` instead;
        # ``Contact.geom1/geom2`` are deprecated for ``geom[:, 0/1]``.
        c = jax.jit(mjx.forward)(mx, mjx.make_data(mx))._impl.contact
        g1, g2 = np.asarray(c.geom[:, 0]), np.asarray(c.geom[:, 1])
        if g1.size == 0:
            raise ValueError("the model has no contact slots (no floor-sole contact possible)")
        self.floor = info.floor_geom_id
        self.feet = np.array([info.foot_geom_ids[s] for s in SIDES])
        self.leg = [set(info.leg_geom_ids[s]) | {info.foot_geom_ids[s]} for s in SIDES]
        self.foot_mask = np.stack([self._pair_mask(g1, g2, self.floor, f) for f in self.feet])
        floor_any = (g1 == self.floor) | (g2 == self.floor)
        self.nonfoot_mask = floor_any & ~self.foot_mask.any(0)
        self.self_mask = np.array([self._is_self(a, b) for a, b in zip(g1, g2, strict=True)],
                                  bool)

    @staticmethod
    def _pair_mask(g1, g2, a, b):
        return ((g1 == a) & (g2 == b)) | ((g1 == b) & (g2 == a))

    def _is_self(self, a, b) -> bool:
        return bool((a in self.leg[0] and b in self.leg[1]) or (a in self.leg[1]
                                                                   and b in self.leg[0]))

    def __call__(self, d: mjx.Data) -> ContactFlags:
        active = d._impl.contact.dist <= 0.0
        return ContactFlags(
            foot=jnp.any(active[None, :] & self.foot_mask, axis=1),
            floor_nonfoot=jnp.any(active & self.nonfoot_mask),
            self_collision=jnp.any(active & self.self_mask))

    def from_mujoco(self, d: mujoco.MjData) -> ContactFlags:
        """The same flags from plain MuJoCo data (its active contacts)."""
        foot = np.zeros(2, bool)
        nonfoot = selfc = False
        for c in d.contact[: d.ncon]:
            if c.dist > 0.0:
                continue
            a, b = int(c.geom1), int(c.geom2)
            for k in range(2):
                foot[k] |= {a, b} == {self.floor, int(self.feet[k])}
            if self.floor in (a, b) and not ({a, b} & set(self.feet.tolist())):
                nonfoot = True
            selfc |= self._is_self(a, b)
        return ContactFlags(jnp.asarray(foot), jnp.asarray(nonfoot), jnp.asarray(selfc))
