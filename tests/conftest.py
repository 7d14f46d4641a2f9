import numpy as np

from drivers.sim.simulation import Simulation


def poster_designation(sim: Simulation, name: str) -> np.ndarray:
    """Corner directions (TL, TR, BR, BL) of a poster as the vehicle sees it now (rad)."""
    c = sim.world.surface(name).corners()  # LL, LR, UR, UL seen from the front
    tl_tr_br_bl = np.array([c[3], c[2], c[1], c[0]])
    az, el, _ = sim.direction_of(tl_tr_br_bl)
    return np.stack([az, el], axis=-1)
