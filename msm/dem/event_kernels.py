"""Contact events, the kernel side (:mod:`msm.dem.events` is the Python side): the inline
helpers with which the step kernel (:func:`msm.dem.engine._body_range`) books each step's contacts
of a body per partner into its slot table and emits finished events into its bounded buffer."""
from __future__ import annotations

from .._jit import njit
from .layout import (E_DISS, E_END, E_ESTAR, E_INDEX, E_KIND, E_MATJ, E_MAXD, E_PEAKF, E_PX, E_PY, E_PYLD,
                     E_PZ, E_REFF, E_T0, E_T1, E_VIN, END_SEPARATED, END_UNLOADED, N_EVS, V_CX, V_CY, V_CZ,
                     V_DISS, V_DL, V_DMIN, V_DS, V_ESTAR, V_F1, V_F2, V_FMIN, V_FS, V_MATJ, V_MAXD, V_MD2,
                     V_NEW, V_P2X, V_P2Y, V_P2Z, V_PEAK, V_PK2, V_PX, V_PY, V_PYLD, V_PZ, V_QS, V_R2, V_REFF,
                     V_RS, V_T0, V_T1, V_TMIN, V_TOUCH, V_UNL, V_V2, V_VIN, V_VL, V_VS)


@njit(inline="always")
def _ev_point(b, q, fs, col, pos, Rm, ev_slot):
    """This step's force-weighted contact point with the slot's partner, in body ``b``'s frame,
    into the three columns from ``col`` (V_PX: the event's peak point; V_P2X: the next cycle's)."""
    cx = ev_slot[b, q, V_CX] / fs - pos[b, 0]
    cy = ev_slot[b, q, V_CY] / fs - pos[b, 1]
    cz = ev_slot[b, q, V_CZ] / fs - pos[b, 2]
    ev_slot[b, q, col] = Rm[b, 0, 0] * cx + Rm[b, 1, 0] * cy + Rm[b, 2, 0] * cz
    ev_slot[b, q, col + 1] = Rm[b, 0, 1] * cx + Rm[b, 1, 1] * cy + Rm[b, 2, 1] * cz
    ev_slot[b, q, col + 2] = Rm[b, 0, 2] * cx + Rm[b, 1, 2] * cy + Rm[b, 2, 2] * cz


@njit(inline="always")
def _ev_add(b, kind, idx, matj, estar, pyld, fn, d, diss, dd, rad, px, py, pz, ev_key, ev_slot, ev_lost, ev_nopen):
    """Book one contact of body ``b`` with partner (``kind``, ``idx``) into this step's sums of
    the partner's slot (taking the next free slot for a new partner; the open slots of a body
    are its ``ev_nopen[b]`` first ones): normal force ``fn`` (N), overlap ``d`` and its rate
    ``dd`` (m, m/s, > 0 approaching), contact radius ``rad`` (m), the body's dissipation
    ``diss`` (J), contact point (world, m).  No free slot: counted in ``ev_lost``."""
    n = ev_nopen[b]
    q = -1
    for r in range(n):
        if ev_key[b, r, 0] == kind and ev_key[b, r, 1] == idx:
            q = r
            break
    if q < 0:
        if n >= ev_key.shape[1]:
            ev_lost[b] += 1
            return
        q = n
        ev_nopen[b] = n + 1
        ev_key[b, q, 0] = kind
        ev_key[b, q, 1] = idx
        for c in range(N_EVS):
            ev_slot[b, q, c] = 0.0
        ev_slot[b, q, V_NEW] = 1.0
        ev_slot[b, q, V_MATJ] = matj
        ev_slot[b, q, V_ESTAR] = estar
        ev_slot[b, q, V_PYLD] = pyld
    ev_slot[b, q, V_FS] += fn
    if d > ev_slot[b, q, V_DS]:
        ev_slot[b, q, V_DS] = d
        ev_slot[b, q, V_VS] = dd
        ev_slot[b, q, V_RS] = rad
    ev_slot[b, q, V_QS] += diss
    ev_slot[b, q, V_CX] += fn * px
    ev_slot[b, q, V_CY] += fn * py
    ev_slot[b, q, V_CZ] += fn * pz
    ev_slot[b, q, V_TOUCH] = 1.0


@njit(inline="always")
def _ev_begin(b, ev_slot, ev_nopen):
    """Zero this step's sums of the open slots of body ``b`` (before its contacts)."""
    for q in range(ev_nopen[b]):
        for c in range(V_FS, V_TOUCH + 1):
            ev_slot[b, q, c] = 0.0


@njit(inline="always")
def _ev_free(b, q, ev_key, ev_slot, ev_nopen):
    """Close slot ``q`` of body ``b``: the last open slot moves into it (the open ones stay first)."""
    last = ev_nopen[b] - 1
    if q != last:
        ev_key[b, q, 0] = ev_key[b, last, 0]
        ev_key[b, q, 1] = ev_key[b, last, 1]
        for c in range(N_EVS):
            ev_slot[b, q, c] = ev_slot[b, last, c]
    ev_key[b, last, 0] = -1
    ev_nopen[b] = last


@njit(inline="always")
def _ev_emit(b, q, t0, t1, peak, maxd, diss, vin, px, py, pz, reff, end, ev_key, ev_slot, ev_out, ev_n,
             ev_lost):
    n = ev_n[b]
    if n >= ev_out.shape[1]:  # cannot happen: the step before returned EVENT_FULL (room for K)
        ev_lost[b] += 1
        return
    ev_out[b, n, E_T0] = t0
    ev_out[b, n, E_T1] = t1
    ev_out[b, n, E_KIND] = ev_key[b, q, 0]
    ev_out[b, n, E_INDEX] = ev_key[b, q, 1]
    ev_out[b, n, E_PEAKF] = peak
    ev_out[b, n, E_MAXD] = maxd
    ev_out[b, n, E_DISS] = diss
    ev_out[b, n, E_VIN] = vin
    ev_out[b, n, E_PX] = px
    ev_out[b, n, E_PY] = py
    ev_out[b, n, E_PZ] = pz
    ev_out[b, n, E_REFF] = reff
    ev_out[b, n, E_MATJ] = ev_slot[b, q, V_MATJ]
    ev_out[b, n, E_ESTAR] = ev_slot[b, q, V_ESTAR]
    ev_out[b, n, E_PYLD] = ev_slot[b, q, V_PYLD]
    ev_out[b, n, E_END] = end
    ev_n[b] = n + 1


@njit(inline="always")
def _ev_end(b, t, dt, cycle, pos, Rm, ev_key, ev_slot, ev_out, ev_n, ev_lost, ev_nopen):
    """After the contacts of body ``b`` at time ``t``: advance each open event with this step's
    sums; emit an event when its partner lets go (no overlap) or, inside a lasting contact, at
    each load cycle: once the force has fallen below ``cycle`` x the event's peak, the event
    ends at the lowest force that follows, and a new one starts there when the force rises
    again to that minimum / ``cycle`` (a zero minimum: any positive force).  Returns the
    number of free slots.  (Backwards over the open slots: a closed slot takes the last one,
    done already.)"""
    for q in range(ev_nopen[b] - 1, -1, -1):
        fs = ev_slot[b, q, V_FS]
        ds = ev_slot[b, q, V_DS]
        vs = ev_slot[b, q, V_VS]
        touch = ev_slot[b, q, V_TOUCH] > 0.0
        if ev_slot[b, q, V_NEW] != 0.0:
            if fs <= 0.0:  # touching without force (or not at all): no event yet
                if not touch:
                    _ev_free(b, q, ev_key, ev_slot, ev_nopen)
                continue
            ev_slot[b, q, V_NEW] = 0.0
            ev_slot[b, q, V_T0] = t - (min(ds / vs, dt) if vs > 0.0 else 0.0)
        elif not touch and fs <= 0.0:  # the partner let go: the event ends
            diss = ev_slot[b, q, V_DISS] + ev_slot[b, q, V_QS]
            t1 = ev_slot[b, q, V_T1]
            if ev_slot[b, q, V_F1] > 0.0:  # the overlap closed inside this step
                vl = ev_slot[b, q, V_VL]
                t1 += min(ev_slot[b, q, V_DL] / -vl, dt) if vl < 0.0 else dt
            _ev_emit(b, q, ev_slot[b, q, V_T0], t1, ev_slot[b, q, V_PEAK], ev_slot[b, q, V_MAXD], diss,
                     ev_slot[b, q, V_VIN], ev_slot[b, q, V_PX], ev_slot[b, q, V_PY], ev_slot[b, q, V_PZ],
                     ev_slot[b, q, V_REFF], END_SEPARATED, ev_key, ev_slot, ev_out, ev_n, ev_lost)
            _ev_free(b, q, ev_key, ev_slot, ev_nopen)
            continue
        else:
            if fs <= 0.0 and ev_slot[b, q, V_F1] > 0.0:  # the force ended inside the overlap
                f1 = ev_slot[b, q, V_F1]
                f2 = ev_slot[b, q, V_F2]
                ev_slot[b, q, V_T1] += dt * min(f1 / (f2 - f1), 1.0) if f2 > f1 else dt
            # ---- load cycles inside a lasting contact
            if ev_slot[b, q, V_UNL] == 0.0:
                if fs < cycle * ev_slot[b, q, V_PEAK]:
                    ev_slot[b, q, V_UNL] = 1.0
                    ev_slot[b, q, V_FMIN] = fs
                    ev_slot[b, q, V_TMIN] = t
                    ev_slot[b, q, V_DMIN] = ev_slot[b, q, V_DISS] + ev_slot[b, q, V_QS]
                    for c in range(V_PK2, V_V2 + 1):
                        ev_slot[b, q, c] = 0.0
            elif fs < ev_slot[b, q, V_FMIN]:
                ev_slot[b, q, V_FMIN] = fs
                ev_slot[b, q, V_TMIN] = t
                ev_slot[b, q, V_DMIN] = ev_slot[b, q, V_DISS] + ev_slot[b, q, V_QS]
                for c in range(V_PK2, V_V2 + 1):
                    ev_slot[b, q, c] = 0.0
            else:
                if fs > ev_slot[b, q, V_PK2]:
                    ev_slot[b, q, V_PK2] = fs
                    ev_slot[b, q, V_R2] = ev_slot[b, q, V_RS]
                    _ev_point(b, q, fs, V_P2X, pos, Rm, ev_slot)
                    ev_slot[b, q, V_V2] = max(ev_slot[b, q, V_V2], vs)
                if ds > ev_slot[b, q, V_MD2]:
                    ev_slot[b, q, V_MD2] = ds
                fmin = ev_slot[b, q, V_FMIN]
                if fs > 0.0 and fs * cycle >= fmin:  # reloaded: the cycle before ends at the minimum
                    t1 = ev_slot[b, q, V_TMIN] if fmin > 0.0 else ev_slot[b, q, V_T1]
                    dmin = ev_slot[b, q, V_DMIN]
                    _ev_emit(b, q, ev_slot[b, q, V_T0], t1, ev_slot[b, q, V_PEAK], ev_slot[b, q, V_MAXD], dmin,
                             ev_slot[b, q, V_VIN], ev_slot[b, q, V_PX], ev_slot[b, q, V_PY], ev_slot[b, q, V_PZ],
                             ev_slot[b, q, V_REFF], END_UNLOADED, ev_key, ev_slot, ev_out, ev_n, ev_lost)
                    ev_slot[b, q, V_T0] = ev_slot[b, q, V_TMIN] if fmin > 0.0 else t
                    ev_slot[b, q, V_PEAK] = ev_slot[b, q, V_PK2]
                    ev_slot[b, q, V_MAXD] = ev_slot[b, q, V_MD2]
                    ev_slot[b, q, V_PX] = ev_slot[b, q, V_P2X]
                    ev_slot[b, q, V_PY] = ev_slot[b, q, V_P2Y]
                    ev_slot[b, q, V_PZ] = ev_slot[b, q, V_P2Z]
                    ev_slot[b, q, V_REFF] = ev_slot[b, q, V_R2]
                    ev_slot[b, q, V_VIN] = ev_slot[b, q, V_V2]
                    ev_slot[b, q, V_DISS] -= dmin
                    ev_slot[b, q, V_UNL] = 0.0
        # ---- this step into the open event
        if fs > 0.0:
            ev_slot[b, q, V_T1] = t
            if fs >= ev_slot[b, q, V_PEAK]:  # loading: the approach speed, the peak and its point
                ev_slot[b, q, V_VIN] = max(ev_slot[b, q, V_VIN], vs)
                ev_slot[b, q, V_PEAK] = fs
                ev_slot[b, q, V_REFF] = ev_slot[b, q, V_RS]
                _ev_point(b, q, fs, V_PX, pos, Rm, ev_slot)
        if ds > ev_slot[b, q, V_MAXD]:
            ev_slot[b, q, V_MAXD] = ds
        ev_slot[b, q, V_DISS] += ev_slot[b, q, V_QS]
        ev_slot[b, q, V_F2] = ev_slot[b, q, V_F1]
        ev_slot[b, q, V_F1] = fs
        ev_slot[b, q, V_DL] = ds
        ev_slot[b, q, V_VL] = vs
    return ev_key.shape[1] - ev_nopen[b]
