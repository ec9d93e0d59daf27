"""The Burckhardt friction curve (Eq. 2.23) and the report's Table 2 of surfaces."""
from __future__ import annotations

from dataclasses import dataclass
import math

from ..errors import ParameterError


@dataclass(frozen=True)
class TyreParams:
    """Burckhardt friction curve mu(s) = c1 (1 - exp(-c2 s)) - c3 s (Eq. 2.23)."""

    c1: float
    c2: float
    c3: float
    surface: str = 'custom'

    @property
    def initial_slope(self) -> float:
        """Return c = dmu/ds at s = 0 (chapter 3's "c")."""
        return self.c1 * self.c2 - self.c3

    @property
    def peak_slip(self) -> float:
        """Resultant slip of the friction peak (dmu/ds = 0), clipped to [0, 1]."""
        if self.c3 <= 0.0:
            return 1.0
        s = math.log(self.c1 * self.c2 / self.c3) / self.c2
        return min(max(s, 0.0), 1.0)

    @property
    def peak_mu(self) -> float:
        """Friction coefficient at :attr:`peak_slip`."""
        return self.mu(self.peak_slip)

    def mu(self, slip: float) -> float:
        """Evaluate the bounded friction law of :mod:`fourwd_sim.core.model.tyre` at one slip."""
        s = min(max(slip, 0.0), 1.0)
        return max(self.c1 * (1.0 - math.exp(-self.c2 * s)) - self.c3 * s, 0.0)


# Table 2 of the report. Two entries are misprinted there and are given here
# as Burckhardt published them (Kiencke & Nielsen, Automotive Control Systems):
# concrete c3 is printed ".05373" (read 0.05373) but is 0.5373, and snow c1 is
# printed 0.11946 but is 0.1946.
SURFACES: dict[str, TyreParams] = {
    'dry_asphalt': TyreParams(1.2801, 23.99, 0.52, 'dry_asphalt'),
    'wet_asphalt': TyreParams(0.857, 33.822, 0.347, 'wet_asphalt'),
    'dry_concrete': TyreParams(1.1973, 25.168, 0.5373, 'dry_concrete'),
    'dry_cobblestones': TyreParams(1.3713, 6.4565, 0.6691, 'dry_cobblestones'),
    'wet_cobblestones': TyreParams(0.4004, 33.708, 0.1204, 'wet_cobblestones'),
    'snow': TyreParams(0.1946, 94.129, 0.0646, 'snow'),
    'ice': TyreParams(0.05, 306.39, 0.0, 'ice'),
}


def surface(name: str) -> TyreParams:
    """Look up a Table 2 surface by name; raises :class:`ParameterError`."""
    try:
        return SURFACES[name]
    except KeyError:
        raise ParameterError(
            f"tyre.surface: unknown surface {name!r}; known: {', '.join(SURFACES)}"
        ) from None
