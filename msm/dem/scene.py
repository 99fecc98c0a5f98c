"""``msm.Scene``: many multi-sphere bodies, planes, bins and triangle meshes.

A scene holds plain, validated objects (HOOMD style): bodies (a
:class:`~msm.body.MultiSphere` template plus a pose and velocity per
instance, and a material), surfaces (:class:`~msm.dem.containers.Plane`,
:class:`~msm.dem.containers.OpenBox`, :class:`~msm.dem.meshsurface.MeshSurface`
or anything trimesh loads), pair overrides and gravity.  ``run`` flattens
them into the arrays of :mod:`msm.dem.engine` (built and run by :mod:`msm.dem.scene_run`) and returns a
:class:`Trajectory`; the scene keeps the final state (and the tangential
springs), so ``settle()`` followed by ``run()`` continues the same motion.

Contacts: sub-sphere against sub-sphere of *other* bodies (a two-level Verlet
list: bounding spheres of the bodies, then the sub-spheres of the bodies that
are near each other, :mod:`msm.dem.neighbors`; the spring history of a pair
``(i, j)`` survives rebuilds), sub-sphere against planes, and sub-sphere
against one triangle mesh made of all mesh surfaces (history keyed by the
feature: face, edge or vertex).  Contact laws, pair materials, the effective
mass at the contact and the time-step rules are those of :func:`msm.drop`.

Impacts per body: an impact is a contact episode of the body with anything
(a surface or another body).  ``peak_normal_force`` is the largest total
normal force on the body during it (N), ``max_deformation`` the deepest
sub-sphere overlap, ``impact_speed``/``rebound_speed`` the normal approach /
separation speed at the deepest contact point when it opens / closes, and
``absorbed_energy`` the energy dissipated in the body's contacts during the
impact, split between the two partners in proportion to their compliance
(1 - nu^2)/E (the body that deforms dissipates; the same rule
:func:`msm.materials.pair` uses for restitution).  On a rigid plane that is
all of it, as in :func:`msm.drop`.  ``bruise_volume`` = the material's
bruise susceptibility times the absorbed energy.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .. import materials as _materials
from .. import quaternion as _quat
from ..body import MultiSphere
from .timestep import check_dt
from .trajectory import Trajectory

__all__ = ["Scene", "Trajectory", "fill_bin"]

G = 9.81
CHUNK_STEPS = 4000
# s: with ``until_rest`` the rest criterion is checked at every multiple of this much simulated time
# (whole steps) from the start of the run, whatever the list rebuilds do to the chunks (it was
# checked only at the end of a chunk of CHUNK_STEPS that no rebuild cut short: the 1000-apple bin
# rebuilt 440 times in 1.64 s and met its first check 1.5 s after it had come to rest... see README)
REST_CHECK_TIME = 0.01
SLEEP_SPEED = 1e-3        # m/s, default speed of a body's points below which it counts as quiet
SLEEP_TIME = 0.05         # s, default time a body must stay quiet before it sleeps
MAX_OVERLAP_FRACTION = 0.5
PARALLEL_MIN_SPHERES = 50_000  # below this many sub-spheres a run uses one thread by default (on a
# shared 2-core machine a parallel region costs more than it saves for smaller scenes)


@dataclass
class _Instance:
    template: MultiSphere
    material: object
    position: np.ndarray
    orientation: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    curvature: object = None  # ContactCurvature or None



def _vec(v, label, default=(0.0, 0.0, 0.0)):
    a = np.asarray(default if v is None else v, float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{label} must be 3 finite numbers (x, y, z), got {v!r}")
    return a


class Scene:
    """Many rigid multi-sphere bodies with surfaces, materials and gravity.

    Parameters
    ----------
    gravity : float (m/s^2, along -z) or (3,) vector
    contact : {"hertz_tsuji", "hertz", "hertz_calibrated", "linear", "thornton", "kuwabara_kono"}
        The normal contact law of every contact (see :mod:`msm.dem.contact`).
    name : str

    Examples
    --------
    >>> scene = msm.Scene()
    >>> scene.add_surface(msm.dem.containers.OpenBox((0.4, 0.3, 0.25)))
    >>> scene.add_body(apple, (0, 0, 0.1), material="apple")
    >>> traj = scene.run(0.5)
    """

    def __init__(self, *, gravity=G, contact="hertz_tsuji", name="scene"):
        from . import contact as _contact

        _contact.law_code(contact)
        g = np.asarray(gravity, float)
        if g.ndim == 0:
            if not (np.isfinite(g) and g >= 0):
                raise ValueError(f"gravity must be >= 0 m/s^2 or a 3-vector, got {gravity!r}")
            g = np.array([0.0, 0.0, -float(g)])
        g = _vec(g, "gravity")
        self.gravity = g
        self.contact = contact
        self.name = str(name)
        self.instances: list[_Instance] = []
        self.planes: list = []
        self.meshes: list = []
        self.overrides: dict = {}
        self.time = 0.0
        self._state = None

    # ------------------------------------------------------------ building
    def add_body(self, body, position, *, orientation=None, velocity=None, angular_velocity=None,
                 material="apple", seed=None, curvature=None) -> int:
        """Add one instance of ``body`` (MultiSphere); returns its index.

        position : (3,) m, centre of mass; orientation as in :func:`msm.drop`;
        velocity (3,) m/s; angular_velocity (3,) rad/s world; material name or Material;
        curvature: the multi-sphere correction of its plane contacts, as in :func:`msm.drop`
        (None: every sub-sphere is its own contact).
        """
        from .drop import _curvature_table

        if not isinstance(body, MultiSphere):
            raise TypeError(f"body must be an msm.MultiSphere, got {type(body).__name__}")
        _materials.get(material)
        q = _quat.as_quaternion(orientation, seed=seed)
        self.instances.append(_Instance(body, material, _vec(position, "position"), np.asarray(q, float),
                                        _vec(velocity, "velocity"), _vec(angular_velocity, "angular_velocity"),
                                        _curvature_table(curvature, body)))
        self._state = None
        return len(self.instances) - 1

    def add_bodies(self, body, positions, *, orientations=None, velocities=None, material="apple"):
        """Add ``K`` instances of one template (positions (K, 3), orientations (K, 4))."""
        positions = np.asarray(positions, float).reshape(-1, 3)
        start = len(self.instances)
        for k, p in enumerate(positions):
            self.add_body(body, p, orientation=None if orientations is None else orientations[k],
                          velocity=None if velocities is None else velocities[k], material=material)
        return range(start, len(self.instances))

    def add_plane(self, point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0), material="steel", *, motion=None,
                  velocity=None):
        """Add an infinite plane; ``motion`` (msm.dem.motion Sine/Table/Function) moves it about
        ``point``, ``velocity`` (Belt/Spin) moves its surface (a conveyor)."""
        from .containers import Plane

        return self.add_surface(Plane(point, normal, material, motion=motion, velocity=velocity))

    def add_surface(self, surface, *, material=None, walls="mesh", motion=None, velocity=None):
        """Add a Plane, an OpenBox (``walls="mesh"``: five finite rectangles;
        ``"planes"``: five infinite inward planes), a MeshSurface, a trimesh or a mesh path.

        ``motion`` (a rigid motion of :mod:`msm.dem.motion`) and ``velocity`` (a Belt or
        Spin) override the surface's own; an OpenBox gives the motion to every wall, about
        the box's floor centre (``walls="planes"``: five moving planes; ``"mesh"``: the
        moving mesh).  Meshes take a velocity (Belt, Spin: a conveyor, a roller) or a rigid
        motion about their ``center``; the meshes of a scene with a moving mesh must all
        share that one motion (the engine meets them in the mesh's own frame)."""
        import copy
        import dataclasses

        from .containers import OpenBox, Plane
        from .meshsurface import MeshSurface
        from .surface_motion import check_motion, check_velocity

        check_motion(motion, "add_surface motion")
        check_velocity(velocity, "add_surface velocity")
        if isinstance(surface, Plane):
            kw = {}
            if material is not None:
                kw["material"] = material
            if motion is not None:
                kw["motion"] = motion
            if velocity is not None:
                kw["velocity"] = velocity
            if kw:
                surface = dataclasses.replace(surface, **kw)
            _materials.get(surface.material)
            self.planes.append(surface)
        elif isinstance(surface, OpenBox):
            if velocity is not None:
                raise ValueError("add_surface velocity: an OpenBox's walls cannot carry one belt or spin; "
                                 "add the floor as a Plane (or a mesh) with velocity=Belt(...)")
            if walls == "planes":
                for pl in surface.planes():
                    if motion is not None:
                        pl = dataclasses.replace(pl, motion=motion, motion_center=surface.floor_center)
                    self.add_surface(pl, material=material)
            elif walls == "mesh":
                m = surface.mesh
                if motion is not None:  # (a copy: the box's cached mesh stays at rest)
                    m = copy.copy(m)
                    m.motion, m.center = motion, np.asarray(surface.floor_center, float).copy()
                if material is not None:
                    m.material = material
                _materials.get(m.material)
                self.meshes.append(m)
            else:
                raise ValueError(f"walls={walls!r}: choose 'mesh' or 'planes'")
        else:
            kw = {} if material is None else {"material": material}
            m = MeshSurface.coerce(surface, **kw)
            if material is not None:
                m.material = material
            if motion is not None or velocity is not None:
                m = copy.copy(m)
                if motion is not None:
                    m.motion = motion
                if velocity is not None:
                    m.velocity = velocity
            _materials.get(m.material)
            self.meshes.append(m)
        self._state = None
        return surface

    def set_pair(self, a, b, *, restitution=None, friction=None):
        """Override restitution and/or friction of the material pair (a, b)."""
        ma, mb = _materials.get(a), _materials.get(b)
        self.overrides[frozenset((ma, mb))] = (restitution, friction)
        self._state = None

    @property
    def n_bodies(self) -> int:
        return len(self.instances)

    def body_positions(self) -> np.ndarray:
        """(B, 3) m: current centres of mass."""
        if self._state is not None:
            return self._state["pos"].copy()
        return np.array([i.position for i in self.instances]).reshape(-1, 3)

    # ------------------------------------------------------------ flattening
    def _materials(self):
        mats: list = []
        idx = {}

        def index(m):
            m = _materials.get(m)
            if m not in idx:
                idx[m] = len(mats)
                mats.append(m)
            return idx[m]

        body_mat = np.array([index(i.material) for i in self.instances], np.int64)
        pl_mat = np.array([index(p.material) for p in self.planes], np.int64)
        mesh_mat = [index(m.material) for m in self.meshes]
        return mats, body_mat, pl_mat, mesh_mat

    def _param_table(self, mats, zeta_of, k_lin):
        from .engine import N_PARAMS
        from .state import pair_row

        M = len(mats)
        params = np.zeros((M, M, N_PARAMS))
        pairs = {}
        for a in range(M):
            for b in range(M):
                e, mu = self.overrides.get(frozenset((mats[a], mats[b])), (None, None))
                try:
                    pr = _materials.pair(mats[a], mats[b], restitution=e, friction=mu)
                except ValueError:
                    continue  # two rigid materials: never in contact with each other
                pairs[a, b] = pr
                ca, cb = mats[a].compliance, mats[b].compliance
                params[a, b] = pair_row(pr, zeta_of(pr.restitution), k_linear=k_lin.get((a, b), 0.0),
                                        share=ca / (ca + cb))
        return params, pairs

    def _limits(self, mats, body_mat, pl_mat, mesh_mat, impact_speed=None):
        """Time-step limits over every kind of contact the scene can meet; returns (limits,
        the material-pair table, the expected impact speed against a surface (m/s), and its
        basis: a dict for ``Trajectory.params["impact_speed_basis"]``).

        The expected impact speed: ``impact_speed`` (m/s) when given, for every contact;
        else the fastest body (centre of mass) plus the free fall from the highest body to
        the lowest surface point plus the fastest moving surface's speed, twice that for two
        bodies meeting.  The free fall is the bound of bodies dropped into a scene; for a
        settled pile it is that of its top fruit to the floor."""
        from . import contact as _contact
        from .state import min_effective_mass
        from .timestep import simultaneous_contacts, step_limits

        zeta_of = lambda e: _contact.damping_ratio(self.contact, e)  # noqa: E731
        g = float(np.linalg.norm(self.gravity))
        pos = np.array([i.position for i in self.instances]) if self._state is None else self._state["pos"]
        vel = np.array([i.velocity for i in self.instances]) if self._state is None else self._state["vel"]
        zs = [pos[:, 2] - np.array([i.template.bounding_radius for i in self.instances])]
        zs += [np.atleast_1d(p.point[2]) for p in self.planes] + [m.vertices[:, 2] for m in self.meshes]
        drop_h = max(0.0, float(pos[:, 2].max() - np.concatenate(zs).min()))
        if impact_speed is None:
            v_body = float(np.linalg.norm(vel, axis=1).max())
            v_surf = self._surface_speed(pos)  # moving surfaces: the relative impact speed
            speed = v_body + math.sqrt(2.0 * g * drop_h) + v_surf
            pair_speed = 2.0 * speed
            basis = {"source": "free fall", "body_speed": v_body, "drop_height": drop_h, "surface_speed": v_surf,
                     "surface": speed, "pair": pair_speed}
        else:
            speed = pair_speed = float(impact_speed)
            basis = {"source": "stated (impact_speed=)", "surface": speed, "pair": pair_speed}
        groups = {}
        for i, inst in enumerate(self.instances):
            groups.setdefault((id(inst.template), int(body_mat[i])), inst.template)
        surf_mats = sorted(set(pl_mat.tolist()) | set(mesh_mat))
        k_lin = {}
        cases = []  # (meff, radii, body material index, partner material index, speed)
        keys = list(groups)
        for (tid, ma) in keys:
            t = groups[tid, ma]
            meff = min_effective_mass(t)
            radii = np.unique(t.radii)
            for i in self.instances:  # a merged contact's radius is the stiffest one it can meet
                if i.template is t and i.curvature is not None:
                    radii = np.unique(np.r_[radii, i.curvature.r_eff.max()])
            merged = all(i.curvature is not None for i in self.instances if i.template is t)
            for ms in surf_mats:
                cases.append((meff, radii, ma, ms, speed, t, not merged))
            for (tid2, mb) in keys:
                t2 = groups[tid2, mb]
                if len(self.instances) < 2:
                    continue
                m2 = 1.0 / (1.0 / meff + 1.0 / min_effective_mass(t2))
                rstar = t.radii.max() * t2.radii.max() / (t.radii.max() + t2.radii.max())
                cases.append((m2, np.array([rstar]), ma, mb, pair_speed, t, False))
        if self.contact == "linear":  # equal undamped contact time to Hertz at the expected speed
            for meff, radii, ma, mb, v, t, _ in cases:
                pr = _materials.pair(mats[ma], mats[mb])
                _, _, tc = _contact.hertz_peak(meff, max(v, 0.05), pr.effective_modulus, float(radii.max()))
                k = meff * (math.pi / tc) ** 2
                k_lin[ma, mb] = k_lin[mb, ma] = max(k, k_lin.get((ma, mb), 0.0))
        params, pairs = self._param_table(mats, zeta_of, k_lin)
        best = None
        for meff, radii, ma, mb, v, t, flat in cases:
            pr = pairs[ma, mb]
            m = mats[ma]
            mult = 1.0
            if flat and t.n > 1:  # several sub-spheres on one surface at once (msm.dem.timestep)
                depth = _contact.hertz_peak(t.mass, max(v, 0.05), pr.effective_modulus, float(t.radii.max()))[1]
                mult = simultaneous_contacts(t, depth, law=self.contact)
            lim = step_limits(multiplicity=mult, meff_min=meff, radii=radii, E_star=pr.effective_modulus,
                              G_star=pr.effective_shear_modulus if pr.friction > 0 else 0.0,
                              zeta=zeta_of(pr.restitution), speed=v, density=m.density,
                              shear_modulus=m.shear_modulus, poisson=m.poisson_ratio, law=self.contact,
                              k_linear=k_lin.get((ma, mb)))
            if best is None:
                best = lim
            else:
                from .timestep import StepLimits

                best = StepLimits(contact_time=min(best.contact_time, lim.contact_time),
                                  critical=min(best.critical, lim.critical),
                                  rayleigh=min(best.rayleigh, lim.rayleigh),
                                  automatic=min(best.automatic, lim.automatic))
        return best, params, speed, basis

    def _surface_speed(self, pos) -> float:
        """Largest speed (m/s) of a moving surface's point near the bodies (msm.dem.surface_motion)."""
        from .surface_motion import surface_speed

        sp = 0.0
        t_end = max(float(getattr(self, "_t_end", 1.0)), 1.0)
        for p in self.planes:
            if p.moving:
                r = float(np.linalg.norm(pos - p.motion_center, axis=1).max())
                sp = max(sp, surface_speed(p.motion, p.velocity, r, t_end))
        for m in self.meshes:
            if getattr(m, "motion", None) is not None:
                r = float(np.linalg.norm(np.r_[m.vertices, pos] - m.center, axis=1).max())
                sp = max(sp, surface_speed(m.motion, None, r, t_end))
            if getattr(m, "velocity", None) is not None:
                r = float(np.linalg.norm(m.vertices - m.velocity.field()[2], axis=1).max())
                sp = max(sp, surface_speed(None, m.velocity, r, t_end))
        return sp

    def _build(self, skin):
        from . import contact as _contact
        from .scene_run import engine_state

        if not self.instances:
            raise ValueError("the scene has no bodies; add some with scene.add_body(...)")
        mats, body_mat, pl_mat, mesh_mat = self._materials()
        lim, params, speed, basis = self._limits(mats, body_mat, pl_mat, mesh_mat)
        inst = self.instances
        g = np.linalg.norm(self.gravity)
        up = (self.planes[0].normal if self.planes else
              (-self.gravity / g if g > 0 else np.array([0.0, 0.0, 1.0])))
        st = engine_state([i.template for i in inst], [i.position for i in inst],
                          [i.orientation for i in inst], [i.velocity for i in inst],
                          [i.angular_velocity for i in inst], body_mat=body_mat, params=params,
                          planes=[(p.point, p.normal) for p in self.planes], pl_mat=pl_mat,
                          meshes=self.meshes, mesh_mat=mesh_mat, curvatures=[i.curvature for i in inst],
                          law=_contact.law_code(self.contact), skin=skin, ref_normal=up,
                          plane_motion=[(p.motion, p.motion_center, p.velocity) for p in self.planes])
        st["limits"] = lim
        st["speed"] = speed
        st["speed_basis"] = basis
        st["impact_speed_stated"] = None
        st["mats"] = mats
        return st

    # ------------------------------------------------------------ running
    def run(self, duration, *, dt=None, record_every=None, record_contacts=False, skin=None,
            allow_unstable_dt=False, until_rest=False, rest_energy=None, threads=None,
            max_overlap_fraction=MAX_OVERLAP_FRACTION, max_record_bytes=None, accuracy=None,
            contact_events=True, record_every_free=None, sleep=False, sleep_speed=SLEEP_SPEED,
            sleep_time=SLEEP_TIME, impact_speed=None) -> Trajectory:
        """Simulate ``duration`` seconds and return the :class:`Trajectory`.

        Parameters
        ----------
        duration : float, s
        dt : float, s, optional
            Automatic from the stiffest contact the scene can meet (sphere-surface
            and sphere-sphere, :func:`msm.dem.timestep.step_limits`) when None; a
            step above the stable limit is refused unless ``allow_unstable_dt``.
        impact_speed : float, m/s, optional
            The fastest normal approach speed the automatic step must resolve, at any
            contact (a surface or another body).  Default: estimated when the scene's
            arrays are built (and again at the first run without it after one with it),
            from the fastest body plus the free fall of the highest body to the lowest
            surface plus the fastest surface, twice that between bodies
            (``Trajectory.params["impact_speed_basis"]``).  For a settled pile that is its
            top fruit falling to the floor, which its fruit never do: on a table shaken
            gently they meet at about the table's speed.  The Hertz contact time goes as
            ``v^-1/5``, so a speed 6x lower gives a 1.4x longer step (the contact still
            resolved with ``STEPS_PER_CONTACT (1 + 2 zeta)`` steps; the stable limit is
            still checked).  The run reports the fastest approach it met
            (``params["impact_speed_seen"]``, from the contact events or the impacts) and
            warns when it exceeds the stated speed; ``contact="linear"`` also takes its
            stiffness from this speed.
        record_every : float, s, optional
            Recording stride while a contact is in motion (whole steps); default 1/25
            of the shortest contact time, at most 2000 frames over the run.
        record_every_free : float, s, optional
            Recording stride otherwise: when no body touches anything or has an impact
            open while moving faster than its rest speed (``sqrt(2e-5 g R)``, R its
            bounding radius: the drop's rest), i.e. in free flight and at rest; default
            ``max(record_every, 1 ms)``, rounded to a multiple of the dense stride.  A
            frame at the dense stride is kept when any body's contact is in motion, so the
            frames during impacts are those of a uniform recording at ``record_every`` and
            the output follows what happened, not the duration; the time column is then not
            uniform and the end state is always recorded.  ``record_every_free=record_every``
            records uniformly.  The memory budget is checked against the dense count.
        sleep : bool
            Let quiet bodies sleep (default False): a body touching something whose points
            move slower than ``sleep_speed`` (m/s) for ``sleep_time`` (s), with every body it
            touches as quiet and no moving surface within the skin, stops being integrated
            (its position, force and contacts frozen; its contacts with static surfaces and
            other sleepers are not evaluated) until an awake body faster than that touches
            it, or a moving surface comes near (then its neighbours wake in turn as it
            moves).  Results then differ from ``sleep=False`` by about what the sleep speed
            allows (benchmarks/bench_sleep.py states the agreement and the saving); with
            ``sleep=False`` the run is bit-identical to one without sleeping.  Sleeping
            carries over to the next run (and to the old bodies after :meth:`drop_body`);
            a change of gravity wakes every body.  ``trajectory.params["asleep_end"]``
            counts the bodies asleep at the end.
        record_contacts : bool
            Also record the per-sub-sphere contact table (memory: frames x spheres).
        skin : float, m, optional
            Verlet margin, default a quarter of the smallest sub-sphere radius.  The
            list holds the sub-sphere pairs of different bodies closer than
            ``r_i + r_j + skin`` and is rebuilt once a sphere has moved ``skin / 2``;
            results do not depend on it (to summation order; with sleeping bodies too), only
            the cost does.  In a
            pile of fruit of overlapping sub-spheres the pairs grow with the skin's shell
            around each sphere: half the largest radius (the old default) kept about 10
            pairs per sub-sphere in a pile of 20-sphere apples, a quarter of the smallest
            keeps 1.2, at a quarter of the CPU time (benchmarks/bench_vibration.py).  A
            rebuild costs about one step, and with ``skin / 2 = r_min / 8`` a body at
            impact speed ``v`` rebuilds every ``r_min / (8 v dt)`` steps (hundreds at
            the usual steps), so the smaller skin costs sparse, fast scenes nothing
            measurable (the 1000-clump lattice of benchmarks/bench_scene.py).  Not given,
            each rebuild takes at most that skin, less where the pairs listed out of
            contact cost more than the rebuilds a smaller skin brings
            (:func:`msm.dem.scene_run.list_skin`: a settling bin of 1000 apples lists
            6,000 sphere pairs instead of 21,000); moving surfaces keep it fixed.  A pile
            run so gives the same bits as at fixed skins of 7.5 and 2 mm (tests/test_sleep.py).
        until_rest : bool
            Stop early once the total kinetic energy falls below ``rest_energy``
            (J; default 1e-7 J per body... see :meth:`settle`), checked every
            ``REST_CHECK_TIME`` (0.01 s) of simulated time from the run's start.
        threads : int, optional
            numba threads for this run (default: one below ``PARALLEL_MIN_SPHERES``
            sub-spheres, numba's setting above).  Results do not depend on it.
        max_record_bytes : float, optional
            Memory budget of the recording (default 1 GiB): a run whose frames would
            exceed it is refused before it starts (``RecordingBudgetError``, naming
            the frames and the fix); more than 2e9 steps likewise (ValueError).
        accuracy : float or dict, optional
            The relative error accepted per impact (peak force, or ``{output: error}``):
            the step is chosen from the accuracy map (:func:`msm.accuracy.choose_scene_dt`);
            give ``dt`` or ``accuracy``, not both.  The trajectory's ``model_choice`` and
            ``error_estimate`` say what was chosen and how accurate it is (also without it).
        contact_events : bool
            Keep every contact event per body and partner (``Trajectory.contact_events``,
            :mod:`msm.dem.events`; the damage records need them).  False saves their
            bookkeeping (about 15% of the step of a pile of small clumps); the trajectory
            then has ``contact_events=None``.
        """
        import numba

        from . import engine as E
        from . import scene_run as R
        from .drop import SimulationError, recording_strides
        from .trajectory import build_trajectory

        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive time (s), got {duration!r}")
        if not self.instances:
            raise ValueError("the scene has no bodies; add some with scene.add_body(...)")
        # the default skin: a quarter of the smallest sub-sphere radius (see the docstring)
        rmin = min(float(i.template.radii.min()) for i in self.instances)
        skin_auto = skin is None
        skin = 0.25 * rmin if skin is None else float(skin)
        if not (np.isfinite(skin) and skin > 0):
            raise ValueError(f"skin must be a positive distance (m), got {skin!r}")
        if self._state is None or self._state["skin"] != skin:
            keep = self._state
            self._t_end = self.time + float(duration)
            self._state = self._build(skin)
            if keep is not None and keep["pos"].shape == self._state["pos"].shape:
                for k in ("pos", "quat", "vel", "Lb"):
                    self._state[k][...] = keep[k]  # (into the packed block: scene_run.pack_bodies)
            carry = getattr(self, "_sleep_carry", None)
            if carry is not None and len(carry[0]) <= len(self.instances):
                nk = len(carry[0])  # the old bodies keep sleeping (drop_body)
                self._state["asleep"][:nk] = carry[0]
                self._state["quiet"][:nk] = carry[1]
                self._state["sleep_gravity"] = carry[2]
            self._sleep_carry = None
            self._state["pairs"] = np.zeros((0, 2), np.int32)
            self._state["fresh"] = True
        st = self._state
        st["ev_par"][1] = 1.0 if contact_events else 0.0
        # the default skin is the largest the lists use: each rebuild may take a smaller one, where the
        # pairs out of contact cost more than the rebuilds it brings (scene_run.list_skin; the results
        # do not depend on it; moving surfaces keep the fixed skin)
        st["skin_auto"] = skin_auto and not st["has_motion"]
        if impact_speed is not None and not (np.isfinite(impact_speed) and impact_speed > 0):
            raise ValueError(f"impact_speed must be a positive speed (m/s), got {impact_speed!r}; "
                             "give None for the automatic estimate")
        stated = None if impact_speed is None else float(impact_speed)
        if st["impact_speed_stated"] != stated:  # the step's limits for another impact speed
            mats, body_mat, pl_mat, mesh_mat = self._materials()
            lim, params, speed, basis = self._limits(mats, body_mat, pl_mat, mesh_mat, impact_speed=stated)
            st["limits"], st["speed"], st["speed_basis"], st["impact_speed_stated"] = lim, speed, basis, stated
            st["params"][...] = params
        lim = st["limits"]
        from .. import accuracy as _acc

        acc_kw = {"contact": self.contact, "e": self._min_restitution(),
                  "treatment": "single" if all(i.curvature is not None or i.template.n == 1
                                               for i in self.instances) else "multi"}
        chosen = None
        if accuracy is not None:
            if dt is not None:
                raise ValueError("give dt or accuracy, not both: accuracy= chooses the time step")
            dt, mc, est = _acc.choose_scene_dt(lim, accuracy, **acc_kw)
            chosen = (mc, est)
        dt = check_dt(dt, lim, allow_unstable_dt=allow_unstable_dt,
                      what="the stiffest contact in this scene")
        if record_every is None:
            record_every = max(lim.contact_time / 25.0, duration / 2000.0)
        stride, coarse = recording_strides(record_every, record_every_free, dt)
        for nm, v in (("sleep_speed", sleep_speed), ("sleep_time", sleep_time)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{nm} must be positive ({'m/s' if nm == 'sleep_speed' else 's'}), got {v!r}")
        n_total = int(math.ceil(duration / dt - 1e-9))
        B = len(self.instances)
        S = st["sph_x"].shape[0]
        from .drop import MAX_RECORD_BYTES, MAX_STEPS, RecordingBudgetError, _check_budget, frame_bytes

        if n_total > MAX_STEPS:
            raise ValueError(f"duration = {duration:.4g} s is {n_total:.3g} steps of dt = {dt:.3g} s (more than "
                             f"{MAX_STEPS:.0e}: hours of integration); give a shorter duration")
        budget = _check_budget(max_record_bytes)
        n_frames = n_total // stride + 1
        need = n_frames * (B * (frame_bytes() - 8) + 8 + (48 * S if record_contacts else 0))
        if need > budget:
            raise RecordingBudgetError(
                f"recording {n_frames} frames of {B} bodies{' with their contacts' if record_contacts else ''} "
                f"needs {need / 2**20:.0f} MiB, over the budget of {budget / 2**20:.0f} MiB "
                f"(max_record_bytes, default {MAX_RECORD_BYTES / 2**20:.0f} MiB): give a larger record_every "
                f"(now {dt * stride:.3g} s), a shorter duration, or a larger budget")
        gap_steps = max(3, int(round(1e-4 / dt)))
        if rest_energy is None:
            rest_energy = 1e-7 * float(np.sum(st["mass"])) * max(float(np.linalg.norm(self.gravity)), 1.0)
        g_now = np.asarray(self.gravity, float)
        if "sleep_gravity" in st and not np.array_equal(st["sleep_gravity"], g_now):
            R.wake_all(st)  # a force changed: every sleeper wakes
        st["sleep_gravity"] = g_now.copy()
        st["skin_dt"] = dt
        R.sleep_state(st, sleep=sleep, sleep_speed=sleep_speed, sleep_steps=math.ceil(sleep_time / dt - 1e-9),
                      rest_speed2=2e-5 * float(np.linalg.norm(self.gravity)) * st["reach"])
        old_threads = numba.get_num_threads()
        if threads is None and S < PARALLEL_MIN_SPHERES:
            threads = 1  # a parallel region costs more than a small scene's step
        if threads is not None:
            numba.set_num_threads(min(int(threads), numba.config.NUMBA_NUM_THREADS))
        try:
            R.rebuild(st)
            if st.pop("fresh", False):
                R.start(st)
            frames = R.first_frame(st, self.time, self.gravity, record_contacts)
            done = 0
            t = t_run0 = self.time
            stopped_at_rest = False
            # the steps between rest checks (until_rest): the stop does not depend on the rebuilds
            check = max(1, round(REST_CHECK_TIME / dt)) if until_rest else 0
            while done < n_total:
                n = min(CHUNK_STEPS, n_total - done)
                if check:
                    n = min(n, check - done % check)
                # one thread: the plain-loop kernel (no parallel region per pass and step)
                status, steps, rec = R.advance(st, n, done, stride, t, dt, self.gravity,
                                               max_overlap_fraction=max_overlap_fraction,
                                               gap_steps=gap_steps, record_contacts=record_contacts,
                                               threads=numba.get_num_threads(), stride_free=coarse,
                                               t_origin=t_run0)
                done += steps
                t += steps * dt
                for k in frames:
                    if k not in ("sf", "sp") or record_contacts:
                        frames[k].append(rec[k])
                if status in (E.BLOWUP_NAN, E.BLOWUP_OVERLAP):
                    bad = int(np.flatnonzero(st["bstat"] == status)[0])
                    what = ("the integration blew up (NaN)" if status == E.BLOWUP_NAN else
                            f"a sub-sphere of body {bad} overlapped by more than "
                            f"{max_overlap_fraction:.0%} of its radius")
                    raise SimulationError(
                        f"{what} at t = {t:.4g} s (body {bad}) with dt = {dt:.3g} s: the contact is too "
                        f"soft for this impact or dt is too large (stable limit {lim.critical:.3g} s)")
                if status == E.MESH_OVERFLOW:
                    raise SimulationError(f"a sub-sphere touches more than {E.MAX_MESH_CONTACTS} mesh "
                                          "features at once; the mesh is finer than the spheres")
                if status == E.IMPACT_OVERFLOW:
                    st["impacts"] = np.concatenate([st["impacts"], np.zeros_like(st["impacts"])], axis=0)
                if until_rest and status in (E.OK, E.REBUILD) and done % check == 0:
                    R.check_packed(st)
                    vel, Lb, inertia = R.kernel_args(st, ("vel", "Lb", "inertia"))
                    ke = sum(float(E.kinetic_energy(b, vel, Lb, st["mass"], inertia)) for b in range(B))
                    if ke < rest_energy:  # (a rebuild due is left to the next run's start)
                        stopped_at_rest = True
                        break
                if status == E.REBUILD:
                    R.rebuild(st)
            t_last = next((float(a[-1]) for a in reversed(frames["time"]) if len(a)), t)
            if coarse > stride and t_last < t - 0.5 * dt:
                last = R.first_frame(st, t, self.gravity, record_contacts)  # the end state, always
                for k in frames:
                    if k not in ("sf", "sp") or record_contacts:
                        frames[k].append(last[k][0])
        finally:
            numba.set_num_threads(old_threads)
        self.time = t
        traj = build_trajectory(self, st, frames, record_contacts, dt, stride, stopped_at_rest)
        traj.params["record_every_free"] = dt * coarse
        traj.params["sleep"] = bool(sleep)
        traj.params["asleep_end"] = int(np.count_nonzero(st["asleep"]))
        traj.model_choice, traj.error_estimate = chosen or _acc.scene_estimate(lim, dt, **acc_kw)
        traj.model_choice["curvature"] = [i.curvature is not None for i in self.instances]
        self._report_impact_speed(traj, st, stated)
        return traj

    @staticmethod
    def _report_impact_speed(traj, st, stated):
        """``params["impact_speed_basis"]`` and ``["impact_speed_seen"]`` (the fastest normal
        approach of the run: contact events, else the impacts; surface and pair contacts), and a
        warning when a stated ``impact_speed`` was exceeded."""
        from .timestep import STEPS_PER_CONTACT

        basis = dict(st["speed_basis"])
        seen = {"surface": 0.0, "pair": 0.0}
        ev = traj.contact_events
        if ev is not None and len(ev.rows):
            v = np.nan_to_num(np.asarray(ev.rows["impact_speed"], float))
            body = np.asarray(ev.rows["partner_kind"]) == "body"
            seen = {"surface": float(v[~body].max(initial=0.0)), "pair": float(v[body].max(initial=0.0))}
        else:
            for imps in traj.impacts:
                for imp in imps:
                    seen["surface"] = max(seen["surface"], float(imp.impact_speed))
        traj.params["impact_speed_basis"] = basis
        traj.params["impact_speed_seen"] = seen
        if stated is None:
            return
        worst = max(seen[k] / basis[k] for k in seen)
        if worst > 1.0:
            warnings.warn(
                f"contacts met at up to {max(seen.values()):.3g} m/s, {worst:.2g}x the impact_speed={stated:.3g} "
                f"m/s the time step was chosen for: the fastest contact is resolved with about "
                f"{STEPS_PER_CONTACT / worst ** 0.2:.0f} instead of {STEPS_PER_CONTACT} steps per contact time "
                f"(times 1 + 2 zeta); give a larger impact_speed, dt=, or impact_speed=None", RuntimeWarning,
                stacklevel=3)

    def _min_restitution(self):
        """The smallest restitution of the pairs the scene's materials can make (for msm.accuracy)."""
        mats = self._materials()[0]
        es = []
        for a in mats:
            for b in mats:
                e, mu = self.overrides.get(frozenset((a, b)), (None, None))
                try:
                    es.append(_materials.pair(a, b, restitution=e).restitution)
                except ValueError:
                    continue
        return min(es) if es else 0.6

    def settle(self, *, max_time=3.0, rest_energy=None, **kwargs) -> Trajectory:
        """Run until the bodies are at rest (total kinetic energy below ``rest_energy``
        J, default 1e-7 J per kg of bodies and m/s^2 of gravity, checked every
        ``REST_CHECK_TIME`` = 0.01 s of simulated time) or ``max_time`` s."""
        return self.run(max_time, until_rest=True, rest_energy=rest_energy, **kwargs)

    def drop_body(self, body, height, *, xy=None, orientation=None, material="apple", seed=None,
                  velocity=None) -> int:
        """Add ``body`` with its lowest point ``height`` m above the highest sub-sphere of the
        bodies under it (or above the highest surface point under it); returns its index."""
        if not (np.isfinite(height) and height >= 0):
            raise ValueError(f"height must be a finite distance >= 0 (m), got {height!r}")
        q = _quat.as_quaternion(orientation, seed=seed)
        R = _quat.to_matrix(q)
        pos = self.body_positions()
        if xy is None:
            xy = pos[:, :2].mean(axis=0) if len(pos) else np.zeros(2)
        xy = np.asarray(xy, float).reshape(2)
        top = -math.inf
        foot = body.bounding_radius
        if self._state is not None:
            from . import engine as E
            from . import scene_run

            scene_run.rotations(self._state["quat"], self._state["Rm"])
            scene_run.check_packed(self._state)
            E.world_spheres(scene_run.kernel_arg(self._state, "pos"), scene_run.kernel_arg(self._state, "Rm"),
                            self._state["sph_body"],
                            self._state["sph_off"], self._state["sph_x"])
            x, r = self._state["sph_x"], self._state["sph_rad"]
        else:
            xs, rs = [], []
            for i in self.instances:
                xs.append(i.position + i.template.centers @ _quat.to_matrix(i.orientation).T)
                rs.append(i.template.radii)
            x = np.concatenate(xs) if xs else np.zeros((0, 3))
            r = np.concatenate(rs) if rs else np.zeros(0)
        under = np.linalg.norm(x[:, :2] - xy, axis=1) < foot + r
        if np.any(under):
            top = float(np.max(x[under, 2] + r[under]))
        for p in self.planes:
            if abs(p.normal[2]) > 0.5:
                top = max(top, float(p.point[2]))
        for m in self.meshes:
            top = max(top, float(m.vertices[:, 2].min()))
        if not np.isfinite(top):
            top = 0.0
        z = top + height + body.lowest_point(R)
        keep = self._state
        if keep is not None and keep.get("sleep_on") and "sleep_gravity" in keep:
            self._sleep_carry = (keep["asleep"].copy(), keep["quiet"].copy(), keep["sleep_gravity"].copy())
        idx = self.add_body(body, (xy[0], xy[1], z), orientation=q, material=material, velocity=velocity)
        if keep is not None:  # carry the settled state of the others
            for k, inst in enumerate(self.instances[:-1]):
                inst.position = keep["pos"][k].copy()
                inst.orientation = keep["quat"][k].copy()
                inst.velocity = keep["vel"][k].copy()
                Rk = _quat.to_matrix(keep["quat"][k])
                inst.angular_velocity = Rk @ (keep["Lb"][k] / keep["inertia"][k])
        return idx



def fill_bin(body, k, box, *, seed=None, material="apple", fill_height=None, gap=0.0, walls="mesh",
             contact="hertz_tsuji", gravity=G, name="bin") -> Scene:
    """A scene with ``k`` copies of ``body`` placed at random in ``box`` (an OpenBox) without
    overlap (:func:`msm.dem.containers.random_insertion`, seeded), at rest; call
    :meth:`Scene.settle` next."""
    from .containers import random_insertion

    ins = random_insertion(body, k, box, seed=seed, fill_height=fill_height, gap=gap)
    scene = Scene(gravity=gravity, contact=contact, name=name)
    scene.add_surface(box, walls=walls)
    scene.add_bodies(body, ins.positions, orientations=ins.orientations, material=material)
    return scene
