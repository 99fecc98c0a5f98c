"""``msm.drop``: one multi-sphere body dropped onto a horizontal plane.

The world frame has z up and the plane z = 0; the body starts at rest
(unless ``velocity`` is given) with its lowest point ``height`` above the
plane, and runs until it rests (or for ``duration``).

A thin builder over the engine of ``msm.Scene`` (:mod:`msm.dem.engine`, run by
:func:`msm.dem.scene_run.advance`): one body, one plane, a two-material pair
table; what is its own is the time step of one impact, the rest detection, the
energy check and the :class:`DropResult`.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from .. import materials as _materials
from .. import quaternion as _quat
from ..body import MultiSphere
from . import contact as _contact
from . import engine as _engine
from . import scene_run as _run
from .results import DropResult, Impact
from .state import min_effective_mass, pair_row
from .timestep import check_dt, simultaneous_contacts, step_limits

__all__ = ["drop", "SimulationError", "prepare_drop"]

G = 9.81
CHUNK_SECONDS = 0.05        # simulated time per kernel call (rest is checked between calls)
REST_WINDOW = 0.02          # s the body must stay quiet to count as resting
MAX_OVERLAP_FRACTION = 0.5  # an overlap beyond half a sub-sphere radius stops the run
MIN_STEPS_PER_CONTACT = 10  # fewer steps per contact: warn (about 2% peak-force error at 10, msm study timestep)
SLOW_IMPACT = 0.2          # gravity x contact time above this fraction of the impact speed: restitution flagged
HERTZ_STRAIN_LIMIT = 0.1    # an overlap beyond 10% of a sub-sphere radius leaves Hertz's small-strain range: flagged
FREE_RECORD_EVERY = 1e-3    # s, default recording stride in free flight and at rest
DENSE_CHUNK_CONTACTS = 4    # a chunk recorded at the contact stride spans this many contact times
MAX_RECORD_BYTES = 1 << 30  # default memory budget of the recorded frames (1 GiB)
MAX_STEPS = 2_000_000_000   # a run of more steps is refused before it starts (hours of integration)


class SimulationError(RuntimeError):
    """The integration failed (blow-up); the message says why and what to change."""


class RecordingBudgetError(ValueError):
    """The recording of a run would exceed its memory budget (``max_record_bytes``)."""


def unique(a):
    """``np.unique(a)`` (the sorted distinct values, one NaN for any) by numpy's own steps, without
    the ``numpy.ma`` check that imports ``numpy.ma`` (~15 ms of a warm ``msm drop``)."""
    ar = np.asarray(a).flatten()
    if ar.dtype.kind not in "biuf":
        return np.unique(ar)
    ar.sort()
    mask = np.empty(ar.shape, dtype=bool)
    mask[:1] = True
    if ar.size and ar.dtype.kind == "f" and np.isnan(ar[-1]):
        first_nan = int(np.searchsorted(ar, ar[-1], side="left"))
        if first_nan > 0:
            mask[1:first_nan] = ar[1:first_nan] != ar[:first_nan - 1]
        mask[first_nan] = True
        mask[first_nan + 1:] = False
    else:
        mask[1:] = ar[1:] != ar[:-1]
    return ar[mask]


def frame_bytes(n_spheres=0):
    """Bytes of one recorded frame of one body (``n_spheres`` > 0: with the sphere contacts)."""
    return 8 * (1 + 3 + 4 + 3 + 3 + 7) + 8 * 6 * n_spheres


def _check_budget(max_record_bytes):
    if max_record_bytes is None:
        return MAX_RECORD_BYTES
    b = float(max_record_bytes)
    if not (np.isfinite(b) and b > 0):
        raise ValueError(f"max_record_bytes must be a positive number of bytes, got {max_record_bytes!r}")
    return b


def recording_strides(record_every, record_every_free, dt):
    """(dense, sparse) recording strides in whole steps, one rule for drops and scenes: frames
    every ``record_every`` while anything touches, every ``record_every_free`` (default
    ``max(record_every, FREE_RECORD_EVERY)``, rounded to a multiple of the dense stride) in
    free flight and at rest."""
    if not (np.isfinite(record_every) and record_every > 0):
        raise ValueError(f"record_every must be a positive time (s), got {record_every!r}")
    stride = max(1, int(round(record_every / dt)))
    if record_every_free is None:
        record_every_free = max(record_every, FREE_RECORD_EVERY)
    if not (np.isfinite(record_every_free) and record_every_free > 0):
        raise ValueError(f"record_every_free must be a positive time (s), got {record_every_free!r}")
    return stride, stride * max(1, int(round(record_every_free / dt / stride)))


def _time_to_surface(st, g):
    """Ballistic time (s) until the body's bounding sphere can first reach the plane z = 0
    (inf if it never will); 0 if it already reaches it."""
    gap = float(st["pos"][0, 2] - st["reach"][0])
    vz = float(st["vel"][0, 2])
    if gap <= 0.0:
        return 0.0
    if g <= 0.0:
        return gap / -vz if vz < 0.0 else math.inf
    return (vz + math.sqrt(vz * vz + 2.0 * g * gap)) / g   # gap + vz t - g t^2 / 2 = 0


def _surface_material(surface):
    if isinstance(surface, str) and surface == "rigid":
        return _materials.LIBRARY["rigid"]
    return _materials.get(surface)


def _initial_velocity(velocity):
    if velocity is None:
        return np.zeros(3)
    v = np.asarray(velocity, float)
    if v.ndim == 0 and not np.isfinite(v):
        raise ValueError(f"velocity must be a finite speed (m/s, downwards) or 3-vector, got {velocity!r}")
    if v.ndim == 0:
        return np.array([0.0, 0.0, -abs(float(v))])
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError("velocity must be a speed (m/s, downwards) or a finite 3-vector")
    return v


def prepare_drop(body, height, *, surface="steel", material="apple", orientation=None,
                 contact="hertz_tsuji", dt=None, seed=None, velocity=None, angular_velocity=None,
                 gravity=G, restitution=None, friction=None, allow_unstable_dt=False, curvature=None,
                 rolling_friction=None, restitution_under_gravity=False, surface_motion=None,
                 surface_velocity=None, t_end=1.0):
    """Validate the inputs and build the kernel state; returns a dict (see :func:`drop`)."""
    from .surface_motion import check_motion, check_velocity, surface_speed

    check_motion(surface_motion, "surface_motion")
    check_velocity(surface_velocity, "surface_velocity", normal=(0.0, 0.0, 1.0))
    if not isinstance(body, MultiSphere):
        raise TypeError(f"body must be an msm.MultiSphere, got {type(body).__name__}; "
                        "build one with msm.MultiSphere(...), MultiSphere.sphere(r, mass=...) or msm.fit, "
                        "or give a Shape or mesh with accuracy=0.02 (msm chooses the fit)")
    if not (np.isfinite(height) and height >= 0):
        raise ValueError(f"height must be a finite distance >= 0 (m), got {height!r}")
    if not (np.isfinite(gravity) and gravity >= 0):
        raise ValueError(f"gravity must be >= 0 (m/s^2), got {gravity!r}")
    law = _contact.law_code(contact)
    mat = _materials.get(material)
    surf = _surface_material(surface)
    pr = _materials.pair(mat, surf, restitution=restitution, friction=friction,
                         rolling_friction=rolling_friction)
    zeta = _contact.damping_ratio(contact, pr.restitution)
    q0 = _quat.as_quaternion(orientation, seed=seed)
    R0 = _quat.to_matrix(q0)
    lowest = body.lowest_point(R0)            # depth of the lowest point below the centre of mass
    curv, curv_what = _curvature_table(curvature, body, describe=True)
    if curv is not None and curv.point is not None:  # the true shape's lowest point decides
        lowest = max(lowest, curv.support(R0.T @ np.array([0.0, 0.0, -1.0])))
    pos0 = np.array([0.0, 0.0, height + lowest])
    v0 = _initial_velocity(velocity)
    w0 = np.zeros(3) if angular_velocity is None else np.asarray(angular_velocity, float).reshape(3)
    if not np.all(np.isfinite(w0)):
        raise ValueError(f"angular_velocity must be a finite 3-vector (rad/s), got {angular_velocity!r}")
    speed = math.sqrt(max(-v0[2], 0.0) ** 2 + 2.0 * gravity * height) + np.linalg.norm(v0[:2])
    moving = surface_motion is not None or surface_velocity is not None
    if moving:  # the relative impact speed: the surface point's speed near the body
        speed += surface_speed(surface_motion, surface_velocity, float(np.linalg.norm(pos0)) + body.bounding_radius,
                               t_end)
    meff = min_effective_mass(body)
    k_lin = None
    if law == 3:  # equal undamped contact time to Hertz at the expected impact speed
        _, _, tc = _contact.hertz_peak(body.mass, max(speed, 0.05), pr.effective_modulus,
                                       float(body.radii.max()))
        k_lin = body.mass * (math.pi / tc) ** 2
    if restitution_under_gravity and gravity > 0 and zeta > 0:
        # the damping that gives the pair's restitution for this drop's weight during the first contact
        r_c = float(curv.r_eff.max()) if curv is not None else float(body.radii.max())
        gamma = _contact.gravity_number(contact, body.mass, max(speed, 1e-3), gravity,
                                        E_star=pr.effective_modulus, R=r_c, k_linear=k_lin)
        zeta = _contact.damping_ratio_under_gravity(contact, pr.restitution, gamma)
    radii = unique(body.radii)
    if curv is not None:  # the merged contact's radius is the stiffest one it can meet
        radii = unique(np.r_[radii, curv.r_eff.max()])
    mult = 1.0
    if curv is None and body.n > 1:  # several sub-spheres landing together stiffen the body's modes
        depth = _contact.hertz_peak(body.mass, max(speed, 0.05), pr.effective_modulus, float(body.radii.max()))[1]
        mult = simultaneous_contacts(body, depth, law=contact)
    lim = step_limits(meff_min=meff, radii=radii, E_star=pr.effective_modulus,
                      G_star=pr.effective_shear_modulus if pr.friction > 0 else 0.0, zeta=zeta,
                      speed=speed, density=mat.density, shear_modulus=mat.shear_modulus,
                      poisson=mat.poisson_ratio, law=contact, k_linear=k_lin, multiplicity=mult)
    dt = check_dt(dt, lim, allow_unstable_dt=allow_unstable_dt)
    dt_note = ""
    if dt > lim.contact_time / MIN_STEPS_PER_CONTACT:
        dt_note = (f"dt = {dt:.3g} s resolves the Hertz contact time {lim.contact_time:.3g} s with only "
                   f"{lim.contact_time / dt:.1f} steps: peak force and restitution may be off by several "
                   f"percent (msm study timestep); use dt <= {lim.contact_time / MIN_STEPS_PER_CONTACT:.3g} s "
                   f"or dt=None")
        warnings.warn(dt_note, RuntimeWarning, stacklevel=3)
    params = np.zeros((2, 2, _engine.N_PARAMS))  # materials: 0 the body, 1 the surface
    params[0, 1] = params[1, 0] = pair_row(pr, zeta, k_linear=0.0 if k_lin is None else k_lin)
    state = _run.engine_state([body], [pos0], [q0], [v0], [w0], body_mat=[0], params=params,
                              planes=[((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))], pl_mat=[1],
                              curvatures=[curv], law=law,
                              plane_motion=[(surface_motion, None, surface_velocity)] if moving else None)
    return {"state": state, "law": law, "dt": float(dt), "limits": lim, "pair": pr, "zeta": zeta, "dt_note": dt_note,
            "material": mat, "surface": surf, "gravity": np.array([0.0, 0.0, -gravity]),
            "speed": speed, "q0": q0, "k_linear": k_lin, "curvature": curv, "v0": v0,
            "restitution_under_gravity": bool(restitution_under_gravity),
            "curvature_source": curv_what, "surface_motion": surface_motion,
            "surface_velocity": surface_velocity}


def _curvature_table(curvature, body, *, describe=False):
    """None, or the ContactCurvature that ``curvature=`` asks for (see :func:`drop`);
    ``describe``: (table, what it is) for ``result.params["curvature"]``."""
    from .curvature import ContactCurvature, check_matches_body, stored

    if curvature is None or (isinstance(curvature, str) and curvature == "auto"):
        c, what = stored(body)         # the model's own correction, when it has one
        if c is not None and what.startswith("model table"):
            check_matches_body(c, body, what="stored curvature table")
    elif curvature is False:
        c, what = None, "off"
    elif isinstance(curvature, ContactCurvature):
        c, what = check_matches_body(curvature, body, what="curvature table"), f"given ({curvature.source or 'table'})"
    elif curvature is True:
        c, what = stored(body)
        if c is not None and what.startswith("model table"):
            check_matches_body(c, body, what="stored curvature table")
        if c is None:
            raise ValueError("curvature=True needs a curvature table on the body "
                             "(body.metadata['contact_curvature'], set by ContactCurvature.attach or "
                             "msm.studies.fit_for_drop, or the fitted shape's hull that msm.fit stores); "
                             "or pass curvature=MESH_OR_SHAPE, or a msm.dem.curvature.ContactCurvature")
    elif isinstance(curvature, str) and curvature == "spheres":
        c, what = ContactCurvature.from_body(body), "union of spheres"
    elif isinstance(curvature, str) or hasattr(curvature, "vertices") or hasattr(curvature, "to_mesh"):
        c, what = ContactCurvature.from_mesh(curvature, body), f"mesh {curvature if isinstance(curvature, str) else ''}".strip()
    else:
        raise ValueError(f"curvature={curvature!r}: give None (the model's own, if any), False, True, "
                         "'spheres', a mesh (trimesh, msm.Shape or path) in the body's fitting frame, or a "
                         "ContactCurvature")
    return (c, what) if describe else c


def drop(body, height, *, surface="steel", material="apple", orientation=None, contact="hertz_tsuji",
         dt=None, duration=None, record_every=None, seed=None, velocity=None, angular_velocity=None,
         gravity=G, restitution=None, friction=None, record_contacts=False, max_duration=5.0,
         allow_unstable_dt=False, skip_far=True, curvature=None, rolling_friction=None,
         min_impact_speed=None, record_every_free=None, max_record_bytes=None,
         restitution_under_gravity=False, surface_motion=None, surface_velocity=None,
         accuracy=None) -> DropResult:
    """Drop a multi-sphere body onto a horizontal plane and simulate every bounce.

    Parameters
    ----------
    body : msm.MultiSphere, or (with ``accuracy``) a Shape, trimesh or mesh path
    height : float, m
        Fall of the body's lowest point onto the plane z = 0.
    surface : str or Material
        A library material name (``"steel"``, ``"wood"``, ``"foam_pad"``...), a
        Material, or ``"rigid"`` (infinitely stiff).
    material : str or Material
        The body's material (elastic constants, restitution, friction, bruising).
        The body's own mass and inertia are used, not the material's density.
    orientation : None, (4,) quaternion (x, y, z, w), (3,) Euler angles (deg, xyz),
        (3, 3) matrix, or ``"random"`` (with ``seed``).
    contact : {"hertz_tsuji", "hertz", "hertz_calibrated", "linear", "thornton"}
    dt : float, s, optional
        Integration step; automatic from the stiffest contact when None. A step
        above the stable limit is refused unless ``allow_unstable_dt``.
    duration : float, s, optional
        Simulated time; None runs until the body rests (at most ``max_duration``).
    record_every : float, s, optional
        Recording stride while the body touches the surface (or may touch it within
        the next few contact times), independent of dt (rounded to a whole number of
        steps); default: 1/25 of the contact time.
    record_every_free : float, s, optional
        Recording stride in free flight and at rest; default ``max(record_every,
        1 ms)``.  The recorded time column is then not uniform; pass
        ``record_every_free=record_every`` for a uniform one.  The end state is
        always recorded.
    max_record_bytes : float, optional
        Memory budget of the recorded frames (default 1 GiB).  A run that reaches it
        stops there with a RuntimeWarning, ``result.ended = "max_record_bytes"`` and
        the frames so far.  A duration of more than 2e9 steps is refused up front.
    max_duration : float, s
        With ``duration=None``: the run stops here if the body has not come to rest
        (``result.ended = "max_duration"``; a warning in ``result.warnings`` when
        nothing happened before).
    velocity : float (downward speed) or (3,) m/s, optional; angular_velocity (3,) rad/s world.
    gravity : float, m/s^2
    restitution, friction, rolling_friction : float, optional
        Override the pair's coefficients (rolling friction: the constant-torque
        rolling resistance that lets a rocking fruit come to rest).
    restitution_under_gravity : bool
        The damping laws give the pair's restitution exactly for a contact without
        external force; under gravity a drop rebounds slower (-1% at e = 0.62, -15 to
        -30% at e = 0.1 for a fruit-sized drop).  True recalibrates the damping ratio
        for this drop's gravity number (``msm.dem.contact.damping_ratio_under_gravity``:
        the scale-free law with the body's weight, solved once), so that the first
        impact rebounds at the requested e (exact for a sphere; later, slower bounces
        have a larger gravity number and rebound a little slower).
    min_impact_speed : float, m/s, optional
        Contacts that start slower than this are settling (rocking, chatter), not
        impacts: they are counted in ``params["settling_contacts"]`` and left out
        of ``impacts``.  Default: 2% of the first impact's speed.
    record_contacts : bool
        Also record per-sub-sphere contact forces and points.
    allow_unstable_dt : bool
        Run a ``dt`` above the stable limit anyway (blow-ups are still detected).
    skip_far : bool
        Skip the sub-spheres while the bounding sphere is clear of the plane (exact).
    curvature : None, False, True, "spheres", mesh / Shape / path, or ContactCurvature
        The multi-sphere correction (:mod:`msm.dem.curvature`): merge the
        simultaneous sub-sphere contacts with the plane into one Hertz contact
        with the equivalent radius of the *true* shape at the contact.  None (the
        default): the model's own correction when it carries one (``msm.fit``
        stores the fitted shape's hull, ``ContactCurvature.attach`` a table), else
        none.  ``True``: the model's own, required; a mesh: the shape the body was
        fitted to (its frame); ``"spheres"``: the union of the body's own spheres;
        ``False``: off, every sub-sphere is its own contact.  ``result.params
        ["curvature"]`` says which was used.
    surface_motion : msm.dem.motion.Sine, Table or Function, optional
        A prescribed rigid motion of the plane about the origin (a vibration table, a
        tilting plate).  ``result.surface_work`` is then the work of the surface on
        the body and ``dissipated_energy`` the kernel's own account, so that
        ``result.energy_balance()`` is a check.
    surface_velocity : msm.dem.motion.Belt or Spin, optional
        The plane's surface moves (a conveyor belt, tangential; a turntable).
    accuracy : float or dict, optional
        The relative error accepted on the first-impact peak force (or
        ``{"peak_force": 0.02, "restitution": 0.05, ...}``): msm chooses the
        cheapest time step and contact treatment (and, for a shape, sphere count and
        fitting) that the measured accuracy map says meets it (:mod:`msm.accuracy`);
        give ``dt`` or ``accuracy``, not both.  Outside the map: a warning and the
        converged choice.  ``result.model_choice`` and ``result.error_estimate`` say
        what was run and how accurate it is (also without ``accuracy``).

    Returns
    -------
    DropResult
        ``ended`` says why the run stopped ("rest", "duration", "max_duration",
        "max_record_bytes", "impact_table_full"); ``warnings`` what the reader of
        its figures must know (overlaps beyond Hertz's small-strain range, an
        in-contact energy excursion, a run that ended before anything happened),
        also printed by ``summary()``.
    """
    from .. import accuracy as _acc

    run_kw = {k: v for k, v in locals().items() if k not in ("body", "height", "accuracy", "_acc")}
    if accuracy is not None:
        return _acc.drop_with_accuracy(body, height, accuracy, run_kw, drop)
    dt_given = dt
    prep = prepare_drop(body, height, surface=surface, material=material, orientation=orientation,
                        contact=contact, dt=dt, seed=seed, velocity=velocity,
                        angular_velocity=angular_velocity, gravity=gravity, restitution=restitution,
                        friction=friction, allow_unstable_dt=allow_unstable_dt, curvature=curvature,
                        rolling_friction=rolling_friction, restitution_under_gravity=restitution_under_gravity,
                        surface_motion=surface_motion, surface_velocity=surface_velocity,
                        t_end=duration if duration is not None else max_duration)
    st, dt, lim = prep["state"], prep["dt"], prep["limits"]
    dt_auto = dt_given is None
    budget = _check_budget(max_record_bytes)
    if record_every is None:
        record_every = lim.contact_time / 25.0
    stride, coarse = recording_strides(record_every, record_every_free, dt)
    if duration is not None and not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive time (s), got {duration!r}")
    if not (np.isfinite(max_duration) and max_duration > 0):
        raise ValueError(f"max_duration must be a positive time (s), got {max_duration!r}")
    t_end = duration if duration is not None else max_duration
    n_total = int(math.ceil(t_end / dt - 1e-9))
    if n_total > MAX_STEPS:
        raise ValueError(f"{'duration' if duration is not None else 'max_duration'} = {t_end:.4g} s is "
                         f"{n_total:.3g} steps of dt = {dt:.3g} s (more than {MAX_STEPS:.0e}: hours of "
                         f"integration); give a shorter duration")
    if n_total < 10 and dt_auto:  # less than a sixth of a contact: not a run (a size or unit slip?)
        raise ValueError(f"{'duration' if duration is not None else 'max_duration'} = {t_end:.4g} s is only "
                         f"{n_total} steps of dt = {dt:.3g} s (the contact time of this body, bounding radius "
                         f"{body.bounding_radius:.3g} m and mass {body.mass:.3g} kg, is "
                         f"{lim.contact_time:.3g} s): check the body's size and units, or give a longer duration")
    # a run of given duration has no rest check between calls: one super-chunk (the recording budget
    # and the touching / free split still cut it; each call costs the unboxing of ~100 arguments and
    # the Python around it)
    chunk_s = CHUNK_SECONDS if duration is None else max(CHUNK_SECONDS, duration)
    chunk = max(stride, int(math.ceil(chunk_s / dt / stride)) * stride)
    grav = prep["gravity"]
    g = float(np.linalg.norm(grav))
    S = body.n
    fbytes = frame_bytes(S if record_contacts else 0)
    gap_steps = max(3, int(round(1e-4 / dt)))  # a separation shorter than 0.1 ms does not end an impact
    dense_len = max(4 * stride, gap_steps + stride, int(math.ceil(DENSE_CHUNK_CONTACTS * lim.contact_time / dt)))

    _run.start(st)
    ke0 = float(_engine.kinetic_energy.py_func(0, st["vel"], st["Lb"], st["mass"], st["inertia"]))
    e_budget = ke0 + body.mass * g * (height + body.bounding_radius)
    frames = _run.first_frame(st, 0.0, grav, record_contacts)
    for k in ("fn", "ft", "def", "el"):  # nothing touches in the initial frame (as the result has it)
        frames[k][0] = np.zeros((1, 1))
    if record_contacts:
        frames["sf"][0] = np.zeros((1, S, 3))
        frames["sp"][0] = np.zeros((1, S, 3))
    stored = fbytes
    quiet_ke = 1e-5 * body.mass * G * body.bounding_radius
    notes = [prep["dt_note"]]  # the result names a coarse step as well as the warning does

    done = 0
    t = 0.0
    quiet_since = None
    ended = "duration" if duration is not None else "max_duration"
    energy_peak = 0.0   # largest energy above the start inside a contact (J)
    while done < n_total:
        # the rest check and the chunk lengths of the old uniform recording: one super-chunk
        sup_end = min(done + chunk, n_total)
        sup_frames = []
        status = _engine.OK
        while done < sup_end:
            # record densely while the body touches (or may touch before the chunk ends),
            # sparsely in free flight and at rest
            touching = st["bout"][0, _engine.O_FN] > 0.0 or st["imp_state"][0, _engine.S_OPEN] == 1.0
            if coarse == stride:  # one stride throughout: nothing to switch, one call to the chunk's end
                s_rec, n = stride, sup_end - done
            elif touching:
                ke_now = float(_engine.kinetic_energy.py_func(0, st["vel"], st["Lb"], st["mass"], st["inertia"]))
                if ke_now < quiet_ke:
                    s_rec, n = coarse, sup_end - done
                else:
                    s_rec, n = stride, min(dense_len, sup_end - done)
            else:
                free = int(min(_time_to_surface(st, g) / dt, float(n_total))) - dense_len
                if free >= dense_len:
                    s_rec, n = coarse, min(free, sup_end - done)
                else:
                    s_rec, n = stride, min(dense_len, sup_end - done)
            n_rec = (done + n) // s_rec - done // s_rec
            room = int((budget - stored) // fbytes)
            if n_rec > room:  # stop where the budget is full: a warning and the data so far
                n = max(0, (done // s_rec + room) * s_rec - done)
                ended = "max_record_bytes"
                if n == 0:
                    break
            status, steps, rec = _run.advance(st, n, done, s_rec, t, dt, grav,
                                              max_overlap_fraction=MAX_OVERLAP_FRACTION, gap_steps=gap_steps,
                                              record_contacts=record_contacts, skip_far=skip_far)
            if status == _engine.BLOWUP_NAN:
                raise SimulationError(f"the integration blew up (NaN) at t = {t + steps * dt:.4g} s with "
                                      f"dt = {dt:.3g} s; use a smaller dt (stable limit {lim.critical:.3g} s)")
            if status == _engine.BLOWUP_OVERLAP:
                raise SimulationError(_overlap_message(prep, body, height, t + steps * dt, dt, lim))
            if status == _engine.IMPACT_OVERFLOW:
                warnings.warn("more impacts than the table holds; stopping the run early", RuntimeWarning)
                ended = "impact_table_full"
            done += steps
            t = done * dt
            n_got = len(rec["time"])
            stored += n_got * fbytes
            for k in frames:
                if k not in ("sf", "sp") or record_contacts:
                    frames[k].append(rec[k])
            sup_frames.append(rec)
            if n_got:
                energy = rec["ke"][:, 0] + rec["el"][:, 0] + rec["pe"][:, 0] - rec["work"][:, 0]
                energy_peak = _energy_check(energy, rec, ke0, e_budget, dt, lim, energy_peak)
            if status == _engine.IMPACT_OVERFLOW or ended == "max_record_bytes":
                break
        if status == _engine.IMPACT_OVERFLOW or ended == "max_record_bytes":
            break
        if duration is None and sup_frames:
            fn = np.concatenate([r["fn"][:, 0] for r in sup_frames])
            kes = np.concatenate([r["ke"][:, 0] for r in sup_frames])
            if len(fn):
                quiet = (fn > 0) & (kes < quiet_ke)
                if quiet.all():
                    first = next(r["time"][0] for r in sup_frames if len(r["time"]))
                    quiet_since = first if quiet_since is None else quiet_since
                    if t - quiet_since >= REST_WINDOW:
                        ended = "rest"
                        break
                else:
                    quiet_since = None
    if ended == "max_record_bytes":
        msg = (f"the recording reached its memory budget of {budget / 2**20:.0f} MiB at t = {t:.4g} s: the run "
               f"stopped there (the result holds the frames so far); give a larger max_record_bytes "
               f"(--max-record-mb), a larger record_every or a shorter duration")
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
        notes.append(msg)
    if energy_peak > 0.01 * e_budget:
        notes.append(f"the energy rose by {energy_peak / e_budget:.2%} of the energy in play inside a stiff "
                     f"contact: the bounded in-contact excursion of the leapfrog at dt = {dt:.3g} s "
                     f"({lim.contact_time / dt:.0f} steps per contact), gone when the contact ends")
    if frames["time"][-1][-1:].size == 0 or frames["time"][-1][-1] < t - 0.5 * dt:  # the end state, always
        last = _run.first_frame(st, t, grav, record_contacts)
        for k in frames:
            if k not in ("sf", "sp") or record_contacts:
                frames[k].append(last[k][0])
    return _acc.annotate(_build_result(body, prep, frames, record_contacts, height=height, surface=surface,
                                       material=material, contact=contact, stride=stride,
                                       at_rest=ended == "rest", min_impact_speed=min_impact_speed,
                                       ended=ended, notes=notes, coarse=coarse, t_run=t), body, height, run_kw,
                         prep=prep)


def _energy_check(energy, rec, ke0, e_budget, dt, lim, peak):
    """Tell a blow-up from the bounded energy excursion of a stiff contact.

    Inside a contact the leapfrog's measured energy (kinetic + elastic + potential)
    oscillates about the true one by O((w dt)^2) and comes back when the contact ends: an
    excursion above the start is noted, not refused, while it stays below a quarter of the
    energy in play.  Out of contact, or beyond that, the energy grew over steps: an error.
    Returns the largest in-contact excursion so far (J above the start)."""
    excess = energy - ke0
    tol = 0.01 * e_budget + 1e-12
    if excess.max() <= tol:
        return peak
    free = rec["fn"][:, 0] == 0.0
    bad_free = free & (excess > tol)
    if bad_free.any() or excess.max() > 0.25 * e_budget:
        i = int(np.flatnonzero(bad_free)[0]) if bad_free.any() else int(np.argmax(excess))
        if bad_free.any():
            why = (f"the body left a contact with more energy than it started with: dt = {dt:.3g} s resolves "
                   f"the contact time {lim.contact_time:.3g} s with {lim.contact_time / dt:.1f} steps, too "
                   f"coarse to conserve energy")
        else:
            why = (f"inside a contact it grew past a quarter of the energy in play: the integration blows "
                   f"up at dt = {dt:.3g} s (estimated stable limit {lim.critical:.3g} s)")
        raise SimulationError(
            f"the total energy grew by {excess[i]:.3g} J ({excess[i] / e_budget:.1%} of the {e_budget:.3g} J "
            f"in play) by t = {rec['time'][i]:.4g} s: {why}; use a smaller dt (dt=None: {lim.automatic:.3g} s)")
    return max(peak, float(excess.max()))


def _overlap_message(prep, body, height, t, dt, lim):
    pr = prep["pair"]
    v = prep["speed"]
    d, _, _ = _contact.hertz_peak(body.mass, max(v, 1e-6), pr.effective_modulus, float(body.radii.max()))
    return (f"a sub-sphere overlapped the surface by more than {MAX_OVERLAP_FRACTION:.0%} of its radius at "
            f"t = {t:.4g} s: the impact at {v:.3g} m/s (a fall of {height:.4g} m) is too hard for this pair "
            f"(E* = {pr.effective_modulus:.3g} Pa; undamped Hertz predicts a {d / float(body.radii.max()):.0%} "
            f"overlap), far outside the contact law's range; lower the height, or use a stiffer material. "
            f"(With dt = {dt:.3g} s against an estimated stable limit {lim.critical:.3g} s, the step is not "
            f"the cause{' ' if dt <= lim.critical else ' unless it exceeds it'}.)")


def _ratio(out, into):
    """Normal restitution from separation and approach speeds (> 0), clipped at 0."""
    return float(max(out, 0.0) / into) if into > 0 else 0.0


def _name(x):
    return x if isinstance(x, str) else getattr(x, "name", str(x))


def _overlap_fraction(body, point, depth):
    """The overlap ``depth`` (m) as a fraction of the radius of the sub-sphere whose surface
    passes nearest the impact point (body frame): exact for one sphere or one radius."""
    if len(unique(body.radii)) == 1:
        return float(depth / body.radii[0])
    gap = np.abs(np.linalg.norm(body.centers - np.asarray(point), axis=1) - body.radii)
    return float(depth / body.radii[int(np.argmin(gap))])


def _build_result(body, prep, frames, record_contacts, *, height, surface, material, contact, stride,
                  at_rest, min_impact_speed=None, ended=None, notes=(), coarse=None, t_run=None):
    from ..damage import energy_bruise
    from .events import collect

    st, dt = prep["state"], prep["dt"]
    cat = {}
    for k in list(frames):  # one series at a time, freeing its chunks: the peak stays near the budget
        if frames[k]:
            cat[k] = np.concatenate(frames[k])
        frames[k] = None
    ke, el, pe = cat["ke"][:, 0], cat["el"][:, 0], cat["pe"][:, 0]
    E = _engine
    e0 = ke[0]
    impacts = []
    mat = prep["material"]
    n_imp = int(st["n_impacts"][0])
    if min_impact_speed is None:
        min_impact_speed = 0.02 * max(-st["impacts"][0, 0, E.I_VIN_COM], 0.0) if n_imp else 0.0
    settling = 0
    moving = prep.get("surface_motion") is not None or prep.get("surface_velocity") is not None
    for k in range(n_imp):
        row = st["impacts"][k, 0]
        vin, vout = row[E.I_VIN_COM], row[E.I_VOUT_COM]  # centre-of-mass normal velocities
        if k > 0 and row[E.I_VIN] < min_impact_speed:  # the contact point's approach speed
            settling += 1   # rocking or chatter while settling, not a bounce
            continue
        # the body was still touching when the run stopped: it did not rebound
        still_touching = (k == n_imp - 1) and st["imp_state"][0, E.S_OPEN] == 1.0 and st["imp_state"][0, E.S_FREE] == 0.0
        rebound = 0.0 if still_touching else max(vout, 0.0)
        # the mechanical-energy balance of the impact; on a moving surface it would include the
        # surface's work on the fruit, so there the contact's own dissipation (as in a Scene)
        absorbed = row[E.I_D1] - row[E.I_D0] if moving else row[E.I_EIN] - row[E.I_EOUT]
        plastic = {} if contact != "thornton" else _contact.bruise_for_impact(  # contact-mechanics bruise
            body.centers, body.radii, row[E.I_PX:E.I_PZ + 1], row[E.I_MAXDEF], prep["pair"].effective_modulus,
            prep["pair"].yield_pressure, mat.poisson_ratio)
        impacts.append(Impact(
            index=len(impacts), ended=not still_touching, t_start=float(row[E.I_TSTART]), t_end=float(row[E.I_TEND]),
            peak_normal_force=float(row[E.I_PEAKF]),
            contact_time=float(row[E.I_TEND] - row[E.I_TSTART]),
            max_deformation=float(row[E.I_MAXDEF]), impact_speed=float(max(-vin, 0.0)),
            rebound_speed=float(rebound),
            restitution=_ratio(0.0 if still_touching else row[E.I_VOUT], row[E.I_VIN]),
            restitution_com=float(rebound / -vin) if vin < 0 else 0.0,
            absorbed_energy=float(absorbed),
            impact_point_body=[float(row[E.I_PX]), float(row[E.I_PY]), float(row[E.I_PZ])],
            peak_tangential_force=float(row[E.I_PEAKFT]),
            max_overlap_fraction=_overlap_fraction(body, row[E.I_PX:E.I_PZ + 1], row[E.I_MAXDEF]),
            bruise_volume=energy_bruise(mat, absorbed), **plastic))
    lim = prep["limits"]
    notes = [n for n in notes if n]
    big = [i for i in impacts if i.max_overlap_fraction > HERTZ_STRAIN_LIMIT]
    if big:
        worst = max(big, key=lambda i: i.max_overlap_fraction)
        notes.append(f"{len(big)} impact(s) overlapped beyond Hertz's small-strain range (10% of the sub-sphere "
                     f"radius): up to {worst.max_overlap_fraction:.0%} at impact {worst.index} "
                     f"({worst.impact_speed:.3g} m/s); peak force and contact time there are extrapolations")
    g_mag = float(np.linalg.norm(prep["gravity"]))
    first = impacts[0] if impacts else None
    if first is not None and first.ended and g_mag * first.contact_time > SLOW_IMPACT * first.impact_speed:
        # gravity's impulse during the contact is a sizeable part of the momentum the contact turns
        notes.append(f"the first impact ({first.impact_speed:.3g} m/s) is so slow that gravity changes the speed by "
                     f"more than {SLOW_IMPACT:.0%} during the contact: its restitution depends on gravity and on "
                     f"the step, not on the material alone (restitution_under_gravity=True calibrates it)")
    if ended == "max_duration" and not impacts:
        g, vz = -float(prep["gravity"][2]), -min(float(prep["v0"][2]), 0.0)
        fall = (math.sqrt(vz * vz + 2.0 * g * height) - vz) / g if g > 0 else (height / vz if vz > 0 else math.inf)
        notes.append(f"the run ended at max_duration = {t_run:.4g} s before anything happened (the fall takes "
                     f"about {fall:.3g} s): no impact; give a larger max_duration")
    params = {"height": float(height), "surface": _name(surface), "material": _name(material),
              "contact": contact, "dt": dt, "record_every": dt * stride, "restitution": prep["pair"].restitution,
              "friction": prep["pair"].friction, "effective_modulus": prep["pair"].effective_modulus,
              "damping_ratio": prep["zeta"], "impact_speed_expected": prep["speed"],
              "dt_critical": lim.critical, "contact_time_hertz": lim.contact_time,
              "rayleigh_time": lim.rayleigh, "at_rest": bool(at_rest), "gravity": float(-prep["gravity"][2]),
              "orientation": [float(x) for x in prep["q0"]],
              "curvature_correction": prep["curvature"] is not None,
              "rolling_friction": prep["pair"].rolling_friction,
              "min_impact_speed": float(min_impact_speed), "settling_contacts": settling,
              "curvature": prep.get("curvature_source", "none" if prep["curvature"] is None else "given"),
              "record_every_free": dt * (coarse or stride), "ended": ended,
              "restitution_under_gravity": bool(prep.get("restitution_under_gravity", False))}
    kw = {}
    if record_contacts:
        sf, sp = cat["sf"], cat["sp"]
        touching = np.any(sf != 0.0, axis=2)
        counts = touching.sum(axis=1)
        kw["contact_offsets"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        fr, sph = np.nonzero(touching)
        kw["contact_sphere"] = sph.astype(np.int64)
        kw["contact_point"] = sp[fr, sph]
        kw["contact_force"] = sf[fr, sph]
    moving = prep.get("surface_motion") is not None or prep.get("surface_velocity") is not None
    if moving:  # the kernel's own account of the dissipation (the balance is then a check)
        kw["surface_motion"] = prep["surface_motion"]
        kw["surface_velocity"] = prep["surface_velocity"]
        diss = cat["diss"][:, 0] - cat["diss"][0, 0]
    else:
        diss = e0 - (ke + el + pe)
    return DropResult(
        body=body, time=cat["time"], position=cat["pos"][:, 0], orientation=cat["quat"][:, 0],
        velocity=cat["vel"][:, 0], angular_velocity=cat["w"][:, 0], normal_force=cat["fn"][:, 0],
        tangential_force=cat["ft"][:, 0], deformation=cat["def"][:, 0], kinetic_energy=ke,
        elastic_energy=el, dissipated_energy=diss, potential_energy=pe, impacts=impacts,
        params=params, ended=ended or "", warnings=notes, surface_work=cat["work"][:, 0],
        contact_events=collect(st, materials=[mat], partner_materials=[mat, prep["surface"]], contact=contact), **kw)
