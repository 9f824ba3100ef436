"""The state: one flat float64 buffer with named, contiguous views.

The layout is assembled from what the ingredients declare: the formulation always carries
``x`` (current positions, m), ``p`` (linear momentum per unit reference volume, kg m-2 s-1)
and ``F`` (deformation gradient); a material adds ``H`` (cofactor) and ``J`` (Jacobian)
when its stress reads them (`solver.materials.needs_H`, `needs_J`); later ingredients add
theirs (entropy ``η`` for thermo-elasticity, ALE mapping fields) through ``extra``. The
time integrator works on whole buffers (`solver.integrator`) and never needs the names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: fields of the total-Lagrangian p-F formulation: name -> shape per particle
BASE_FIELDS = (("x", (3,)), ("p", (3,)), ("F", (3, 3)))


@dataclass(frozen=True)
class StateLayout:
    """Field names and per-particle shapes, in buffer order, for ``n`` particles."""

    n: int
    fields: tuple

    @classmethod
    def assemble(cls, n, *, carry_H=False, carry_J=False, extra=()):
        """The formulation's fields, then the material's (``H``, ``J``), then ``extra``
        (``(name, shape)`` pairs declared by other ingredients)."""
        fields = list(BASE_FIELDS)
        if carry_H:
            fields.append(("H", (3, 3)))
        if carry_J:
            fields.append(("J", ()))
        names = {f for f, _ in fields}
        for name, shape in extra:
            if name in names:
                raise ValueError(f"state field {name!r} declared twice")
            names.add(name)
            fields.append((name, tuple(shape)))
        return cls(int(n), tuple(fields))

    @property
    def size(self) -> int:
        """Length of the flat buffer."""
        return sum(self.n * int(np.prod(s)) for _, s in self.fields)

    def names(self):
        return [f for f, _ in self.fields]

    def offset(self, name) -> int:
        """Index of field ``name``'s first entry in the flat buffer (its entry ``(a, c)``
        of a vector field is at ``offset + 3 a + c``); KeyError for an absent field."""
        off = 0
        for f, shape in self.fields:
            if f == name:
                return off
            off += self.n * int(np.prod(shape))
        raise KeyError(name)

    def views(self, buf, out=None):
        """Named views of a flat buffer laid out like the state (dict name -> array)."""
        out = {} if out is None else out
        off = 0
        for name, shape in self.fields:
            size = self.n * int(np.prod(shape))
            out[name] = buf[off : off + size].reshape((self.n,) + shape)
            off += size
        return out

    def __iter__(self):  # (name, shape) pairs, as `Simulation.layout` always gave
        return iter(self.fields)

    def __len__(self):
        return len(self.fields)
