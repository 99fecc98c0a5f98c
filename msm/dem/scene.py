"""``msm.Scene``: many multi-sphere bodies, planes, bins and triangle meshes.

A scene holds plain, validated objects (HOOMD style): bodies (a
:class:`~msm.body.MultiSphere` template plus a pose and velocity per
instance, and a material), surfaces (:class:`~msm.dem.containers.Plane`,
:class:`~msm.dem.containers.OpenBox`, :class:`~msm.dem.meshsurface.MeshSurface`
or anything trimesh loads), pair overrides and gravity.  ``run`` flattens
them into the arrays of :mod:`msm.dem.scene_engine` and returns a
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
from dataclasses import asdict, dataclass, field

import numpy as np

from .. import materials as _materials
from .. import quaternion as _quat
from ..body import MultiSphere
from .timestep import check_dt

__all__ = ["Scene", "Trajectory", "fill_bin"]

G = 9.81
CHUNK_STEPS = 4000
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


@dataclass
class Trajectory:
    """What :meth:`Scene.run` returns: per-frame series with a body axis.

    ``n`` frames, ``B`` bodies (frame 0 is the state at the start):

    ==================  ==========  =====  ========================================
    time                (n,)        s
    position            (n, B, 3)   m      centre of mass, world
    orientation         (n, B, 4)          quaternion (x, y, z, w), body -> world
    velocity            (n, B, 3)   m/s
    angular_velocity    (n, B, 3)   rad/s  world
    normal_force        (n, B)      N      sum of the normal contact forces on the body
    tangential_force    (n, B)      N      magnitude of the summed tangential forces
    deformation         (n, B)      m      deepest sub-sphere overlap of the body
    kinetic_energy      (n, B)      J
    elastic_energy      (n, B)      J      the body's share of its contacts' springs
    dissipated_energy   (n, B)      J      cumulative, the body's share
    potential_energy    (n, B)      J      -m g . (x - x_0)
    ==================  ==========  =====  ========================================

    ``impacts[b]`` is the list of :class:`~msm.dem.results.Impact` of body ``b``.
    Optional contacts (``record_contacts=True``): one CSR table over frames,
    frame ``i`` owning rows ``contact_offsets[i]:contact_offsets[i+1]`` of
    ``contact_body`` (body index), ``contact_sphere`` (sub-sphere index within
    the body), ``contact_point`` (world, m) and ``contact_force`` (N, the total
    force on that sub-sphere).  ``surfaces``: the planes as dicts with
    ``point`` and ``normal``; ``meshes``: the triangle-mesh surfaces as dicts
    with ``name``, ``vertices`` (V, 3) m and ``faces`` (F, 3).  The layout is what :func:`msm.replay.save_rrd`
    reads.
    """

    bodies: list
    time: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    normal_force: np.ndarray
    tangential_force: np.ndarray
    deformation: np.ndarray
    kinetic_energy: np.ndarray
    elastic_energy: np.ndarray
    dissipated_energy: np.ndarray
    potential_energy: np.ndarray
    impacts: list = field(default_factory=list)
    contact_offsets: np.ndarray | None = None
    contact_body: np.ndarray | None = None
    contact_sphere: np.ndarray | None = None
    contact_point: np.ndarray | None = None
    contact_force: np.ndarray | None = None
    surfaces: list = field(default_factory=list)
    meshes: list = field(default_factory=list)
    params: dict = field(default_factory=dict)
    name: str = "msm scene"

    @property
    def n_frames(self) -> int:
        return int(self.time.shape[0])

    @property
    def n_bodies(self) -> int:
        return len(self.bodies)

    def impact_rows(self) -> list[dict]:
        """One dict per impact of every body, with its ``body`` index."""
        return [{"body": b, **asdict(i)} for b, imps in enumerate(self.impacts) for i in imps]

    def summary(self) -> str:
        p = self.params
        lines = [f"{self.name}: {self.n_bodies} bodies, {p.get('n_spheres', '?')} sub-spheres, "
                 f"{self.time[-1]:.4g} s simulated at dt {p.get('dt', float('nan')) * 1e6:.3g} us, "
                 f"{sum(len(i) for i in self.impacts)} impacts"]
        for b, imps in enumerate(self.impacts):
            if imps:
                big = max(imps, key=lambda i: i.peak_normal_force)
                lines.append(f"  body {b:4d} {self.bodies[b].name}: {len(imps)} impacts, largest "
                             f"{big.peak_normal_force:.2f} N, absorbed "
                             f"{sum(i.absorbed_energy for i in imps) * 1e3:.3f} mJ")
        return "\n".join(lines)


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
    contact : {"hertz_tsuji", "hertz", "hertz_calibrated", "linear"}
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
                 material="apple", seed=None) -> int:
        """Add one instance of ``body`` (MultiSphere); returns its index.

        position : (3,) m, centre of mass; orientation as in :func:`msm.drop`;
        velocity (3,) m/s; angular_velocity (3,) rad/s world; material name or Material.
        """
        if not isinstance(body, MultiSphere):
            raise TypeError(f"body must be an msm.MultiSphere, got {type(body).__name__}")
        _materials.get(material)
        q = _quat.as_quaternion(orientation, seed=seed)
        self.instances.append(_Instance(body, material, _vec(position, "position"), np.asarray(q, float),
                                        _vec(velocity, "velocity"), _vec(angular_velocity, "angular_velocity")))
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

    def add_plane(self, point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0), material="steel"):
        from .containers import Plane

        return self.add_surface(Plane(point, normal, material))

    def add_surface(self, surface, *, material=None, walls="mesh"):
        """Add a Plane, an OpenBox (``walls="mesh"``: five finite rectangles;
        ``"planes"``: five infinite inward planes), a MeshSurface, a trimesh or a mesh path."""
        from .containers import OpenBox, Plane
        from .meshsurface import MeshSurface

        if isinstance(surface, Plane):
            if material is not None:
                surface = Plane(surface.point, surface.normal, material, surface.name)
            _materials.get(surface.material)
            self.planes.append(surface)
        elif isinstance(surface, OpenBox):
            if walls == "planes":
                for pl in surface.planes():
                    self.add_surface(pl, material=material)
            elif walls == "mesh":
                m = surface.mesh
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
        from .scene_engine import (N_PARAMS, P_ESTAR, P_GSTAR, P_KLIN, P_MU, P_MUR, P_SHARE, P_ZETA)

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
                params[a, b, P_ESTAR] = pr.effective_modulus
                params[a, b, P_GSTAR] = pr.effective_shear_modulus
                params[a, b, P_ZETA] = zeta_of(pr.restitution)
                params[a, b, P_MU] = pr.friction
                params[a, b, P_MUR] = pr.rolling_friction
                params[a, b, P_SHARE] = ca / (ca + cb)
                params[a, b, P_KLIN] = k_lin.get((a, b), 0.0)
        return params, pairs

    def _limits(self, mats, body_mat, pl_mat, mesh_mat):
        """Time-step limits over every kind of contact the scene can meet."""
        from . import contact as _contact
        from .state import min_effective_mass
        from .timestep import step_limits

        zeta_of = lambda e: _contact.damping_ratio(self.contact, e)  # noqa: E731
        g = float(np.linalg.norm(self.gravity))
        pos = np.array([i.position for i in self.instances]) if self._state is None else self._state["pos"]
        vel = np.array([i.velocity for i in self.instances]) if self._state is None else self._state["vel"]
        zs = [pos[:, 2] - np.array([i.template.bounding_radius for i in self.instances])]
        zs += [np.atleast_1d(p.point[2]) for p in self.planes] + [m.vertices[:, 2] for m in self.meshes]
        drop_h = max(0.0, float(pos[:, 2].max() - np.concatenate(zs).min()))
        speed = float(np.linalg.norm(vel, axis=1).max()) + math.sqrt(2.0 * g * drop_h)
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
            for ms in surf_mats:
                cases.append((meff, np.unique(t.radii), ma, ms, speed, t))
            for (tid2, mb) in keys:
                t2 = groups[tid2, mb]
                if len(self.instances) < 2:
                    continue
                m2 = 1.0 / (1.0 / meff + 1.0 / min_effective_mass(t2))
                rstar = t.radii.max() * t2.radii.max() / (t.radii.max() + t2.radii.max())
                cases.append((m2, np.array([rstar]), ma, mb, 2.0 * speed, t))
        if self.contact == "linear":  # equal undamped contact time to Hertz at the expected speed
            for meff, radii, ma, mb, v, t in cases:
                pr = _materials.pair(mats[ma], mats[mb])
                _, _, tc = _contact.hertz_peak(meff, max(v, 0.05), pr.effective_modulus, float(radii.max()))
                k = meff * (math.pi / tc) ** 2
                k_lin[ma, mb] = k_lin[mb, ma] = max(k, k_lin.get((ma, mb), 0.0))
        params, pairs = self._param_table(mats, zeta_of, k_lin)
        best = None
        for meff, radii, ma, mb, v, t in cases:
            pr = pairs[ma, mb]
            m = mats[ma]
            lim = step_limits(meff_min=meff, radii=radii, E_star=pr.effective_modulus,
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
        return best, params, speed

    def _build(self, skin):
        from . import contact as _contact
        from . import scene_engine as E
        from .meshsurface import MeshSurface
        from .state import flatten_bodies

        if not self.instances:
            raise ValueError("the scene has no bodies; add some with scene.add_body(...)")
        mats, body_mat, pl_mat, mesh_mat = self._materials()
        lim, params, speed = self._limits(mats, body_mat, pl_mat, mesh_mat)
        inst = self.instances
        st = flatten_bodies([i.template for i in inst], [i.position for i in inst],
                            [i.orientation for i in inst], [i.velocity for i in inst],
                            [i.angular_velocity for i in inst], n_planes=max(len(self.planes), 1))
        B = len(inst)
        S = int(st["sph_first"][-1])
        st["reach"] = st.pop("bound_r")
        st["inv_mass"] = 1.0 / st["mass"]
        st["inv_inertia"] = 1.0 / st["inertia"]
        # body-frame bounding box of each body's spheres: centre and half extents (m)
        first = st["sph_first"][:-1]
        lo = np.minimum.reduceat(st["sph_off"] - st["sph_rad"][:, None], first, axis=0)
        hi = np.maximum.reduceat(st["sph_off"] + st["sph_rad"][:, None], first, axis=0)
        st["box_c"] = np.ascontiguousarray(0.5 * (lo + hi))
        st["box_h"] = np.ascontiguousarray(0.5 * (hi - lo))
        st["pair_body"] = np.zeros(B, np.int8)
        st["body_mat"] = body_mat
        st["sph_body"] = np.repeat(np.arange(B), np.diff(st["sph_first"])).astype(np.int64)
        st["Rm"] = np.empty((B, 3, 3))
        st["vpred"] = np.zeros((B, 3))
        st["wpred"] = np.zeros((B, 3))
        st["active"] = np.zeros(B, np.int8)
        st["was_active"] = np.ones(B, np.int8)
        st["near_list"] = np.zeros(B, np.int8)
        st["sph_x"] = np.zeros((S, 3))
        st["shear_pl"] = np.zeros((S, len(self.planes), 3))
        del st["shear"]
        st["pl_point"] = np.array([p.point for p in self.planes], float).reshape(-1, 3)
        st["pl_normal"] = np.array([p.normal for p in self.planes], float).reshape(-1, 3)
        st["pl_mat"] = pl_mat
        st["params"] = params
        if self.meshes:
            mesh = self.meshes[0] if len(self.meshes) == 1 else _merge_meshes(self.meshes)
            owner = _face_owner(self.meshes, mesh)
            face_mat = np.asarray(mesh_mat, np.int64)[owner]
            st["has_mesh"] = True
        else:
            mesh = MeshSurface([[1e9, 1e9, 1e9], [1e9 + 1, 1e9, 1e9], [1e9, 1e9 + 1, 1e9]], [[0, 1, 2]])
            face_mat = np.zeros(1, np.int64)
            st["has_mesh"] = False
        vface = np.zeros(len(mesh.vertices), np.int64)
        vface[mesh.faces[:, ::-1].reshape(-1)] = np.repeat(np.arange(len(mesh.faces)), 3)
        nf = max(len(mesh.faces), len(mesh.edges), len(mesh.vertices))
        feat = np.zeros((3, nf), np.int64)
        feat[0, :len(mesh.faces)] = face_mat
        feat[1, :len(mesh.edges)] = face_mat[mesh.edge_faces[:, 0]]
        feat[2, :len(mesh.vertices)] = face_mat[vface]
        st["mesh_obj"] = mesh
        st["mesh"] = mesh.arrays
        st["feat_mat"] = feat
        st["cand_counts"] = np.zeros(S + 1, np.int64)
        st["cand_tris"] = np.zeros(0, np.int64)
        st["msh_key"] = np.full((S, E.MAX_MESH_CONTACTS, 2), -1, np.int64)
        st["msh_shear"] = np.zeros((S, E.MAX_MESH_CONTACTS, 3))
        st["mscr"] = _mesh_scratch(E.MAX_MESH_CONTACTS)
        st["pairs"] = np.zeros((0, 2), np.int32)
        st["pair_shear"] = np.zeros((0, 3))
        st["bout"] = np.zeros((B, E.N_OUT))
        st["bstat"] = np.zeros(B, np.int64)
        st["impacts"] = np.zeros((B, 256, E.N_IMPACT))
        st["diss_total"] = np.zeros(B)
        st["pos_build"] = st["pos"].copy()
        st["quat_build"] = st["quat"].copy()
        st["limits"] = lim
        st["speed"] = speed
        st["mats"] = mats
        st["law"] = _contact.law_code(self.contact)
        st["skin"] = float(skin)
        st["buffers"] = [None, None]
        st["n_builds"] = 0
        return st

    def _rebuild(self, st):
        """Verlet lists for the current positions: sphere pairs (history merged), mesh candidates."""
        from . import scene_engine as E
        from .meshsurface import mesh_candidates_kernel
        from .neighbors import find_pairs

        E.rotations(st["quat"], st["Rm"])
        E.world_spheres(st["pos"], st["Rm"], st["sph_body"], st["sph_off"], st["sph_x"])
        B = st["pos"].shape[0]
        S = st["sph_x"].shape[0]
        skin = st["skin"]
        near = np.zeros(B, np.int8)
        pairs = np.zeros((0, 2), np.int32)
        if B > 1:
            bp, st["buffers"][0] = find_pairs(st["pos"], st["reach"], np.arange(B), skin,
                                              buffer=st["buffers"][0])
            if len(bp):
                close = np.zeros(B, bool)
                close[bp.reshape(-1)] = True
                sub = np.flatnonzero(close[st["sph_body"]])
                sp, st["buffers"][1] = find_pairs(st["sph_x"][sub], st["sph_rad"][sub],
                                                  st["sph_body"][sub], skin, buffer=st["buffers"][1])
                pairs = sub[sp].astype(np.int32)
        # the springs of pairs that stay in the list keep their history
        new_shear = np.zeros((len(pairs), 3))
        old = st["pairs"]
        if len(old) and len(pairs):
            ko = old[:, 0].astype(np.int64) * S + old[:, 1]
            kn = pairs[:, 0].astype(np.int64) * S + pairs[:, 1]
            at = np.minimum(np.searchsorted(ko, kn), len(ko) - 1)
            hit = ko[at] == kn
            new_shear[hit] = st["pair_shear"][at[hit]]
        st["pairs"] = np.ascontiguousarray(pairs)
        st["pair_shear"] = new_shear
        npairs = len(pairs)
        st["pcount"] = np.concatenate([[0], np.cumsum(np.bincount(pairs[:, 0], minlength=S))]).astype(np.int64)
        order = np.argsort(pairs[:, 1], kind="stable")
        st["jcount"] = np.concatenate([[0], np.cumsum(np.bincount(pairs[:, 1], minlength=S))]).astype(np.int64)
        st["jlist"] = order.astype(np.int64)
        for k in ("pair_f", "pair_mi", "pair_mj"):
            st[k] = np.zeros((npairs, 3))
        st["pair_q"] = np.zeros((npairs, E.N_Q))
        pair_body = np.zeros(B, np.int8)
        if npairs:
            pair_body[st["sph_body"][pairs.reshape(-1)]] = 1
        st["pair_body"] = pair_body
        near[pair_body != 0] = 1
        if st["has_mesh"]:
            cc = st["cand_counts"]
            cap = max(16, len(st["cand_tris"]), 2 * S)
            while True:
                tris = np.empty(cap, np.int64)
                n = int(mesh_candidates_kernel(st["sph_x"], st["sph_rad"], skin, st["mesh"], cc, tris))
                if n <= cap:
                    break
                cap = int(1.25 * n) + 16
            st["cand_tris"] = tris[:n]
            per = np.diff(cc)
            near[st["sph_body"][per > 0]] = 1
            cap = max(E.MAX_MESH_CONTACTS, int(per.max()) if len(per) else 0)
            if st["mscr"][0].shape[1] < cap:
                st["mscr"] = _mesh_scratch(cap)
        st["near_list"] = near
        st["pos_build"] = st["pos"].copy()
        st["quat_build"] = st["quat"].copy()
        st["n_builds"] += 1

    # ------------------------------------------------------------ running
    def run(self, duration, *, dt=None, record_every=None, record_contacts=False, skin=None,
            allow_unstable_dt=False, until_rest=False, rest_energy=None, threads=None,
            max_overlap_fraction=MAX_OVERLAP_FRACTION) -> Trajectory:
        """Simulate ``duration`` seconds and return the :class:`Trajectory`.

        Parameters
        ----------
        duration : float, s
        dt : float, s, optional
            Automatic from the stiffest contact the scene can meet (sphere-surface
            and sphere-sphere, :func:`msm.dem.timestep.step_limits`) when None; a
            step above the stable limit is refused unless ``allow_unstable_dt``.
        record_every : float, s, optional
            Recording stride (whole steps); default 1/25 of the shortest contact
            time, at most 2000 frames.
        record_contacts : bool
            Also record the per-sub-sphere contact table (memory: frames x spheres).
        skin : float, m, optional
            Verlet margin, default half the largest sub-sphere radius.
        until_rest : bool
            Stop early once the total kinetic energy falls below ``rest_energy``
            (J; default 1e-7 J per body... see :meth:`settle`).
        threads : int, optional
            numba threads for this run (default: one below ``PARALLEL_MIN_SPHERES``
            sub-spheres, numba's setting above).  Results do not depend on it.
        """
        import numba

        from . import scene_engine as E
        from .drop import SimulationError
        from .results import Impact

        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive time (s), got {duration!r}")
        if not self.instances:
            raise ValueError("the scene has no bodies; add some with scene.add_body(...)")
        rmax = max(float(i.template.radii.max()) for i in self.instances) if self.instances else 0.0
        skin = 0.5 * rmax if skin is None else float(skin)
        if not (np.isfinite(skin) and skin > 0):
            raise ValueError(f"skin must be a positive distance (m), got {skin!r}")
        if self._state is None or self._state["skin"] != skin:
            keep = self._state
            self._state = self._build(skin)
            if keep is not None and keep["pos"].shape == self._state["pos"].shape:
                for k in ("pos", "quat", "vel", "Lb"):
                    self._state[k] = keep[k]
            self._state["pairs"] = np.zeros((0, 2), np.int32)
            self._state["fresh"] = True
        st = self._state
        lim = st["limits"]
        dt = check_dt(dt, lim, allow_unstable_dt=allow_unstable_dt,
                      what="the stiffest contact in this scene")
        if record_every is None:
            record_every = max(lim.contact_time / 25.0, duration / 2000.0)
        if not (np.isfinite(record_every) and record_every > 0):
            raise ValueError(f"record_every must be a positive time (s), got {record_every!r}")
        stride = max(1, int(round(record_every / dt)))
        n_total = int(math.ceil(duration / dt - 1e-9))
        B = len(self.instances)
        S = st["sph_x"].shape[0]
        gap_steps = max(3, int(round(1e-4 / dt)))
        if rest_energy is None:
            rest_energy = 1e-7 * float(np.sum(st["mass"])) * max(float(np.linalg.norm(self.gravity)), 1.0)
        old_threads = numba.get_num_threads()
        if threads is None and S < PARALLEL_MIN_SPHERES:
            threads = 1  # a parallel region costs more than a small scene's step
        if threads is not None:
            numba.set_num_threads(min(int(threads), numba.config.NUMBA_NUM_THREADS))
        # one thread: the plain-loop kernel (no parallel region per pass and step)
        kernel = E.steps_serial if numba.get_num_threads() == 1 else E.steps_parallel
        try:
            self._rebuild(st)
            if st.pop("fresh", False):
                E.initial_forces(st["law"], st["pos"], st["vel"], st["Lb"], st["mass"], st["inertia"],
                                 st["inv_mass"], st["inv_inertia"], st["reach"], st["body_mat"], st["force"], st["torque"], st["Rm"],
                                 st["vpred"], st["wpred"], st["sph_first"], st["sph_body"], st["sph_off"],
                                 st["sph_rad"], st["sph_x"], st["params"], st["pl_point"], st["pl_normal"],
                                 st["pl_mat"], st["pairs"], st["pcount"], st["jcount"], st["jlist"])
                st["pe_ref"] = st["pos"].copy()
            frames = self._first_frame(st, record_contacts)
            done = 0
            t = self.time
            stopped_at_rest = False
            while done < n_total:
                n = min(CHUNK_STEPS, n_total - done)
                n_rec = (done + n) // stride - done // stride
                rec = _rec_buffers(n_rec, B, S if record_contacts else 0)
                status, steps, got = kernel(
                    n, done, stride, t, dt, st["law"], self.gravity, st["skin"], max_overlap_fraction,
                    gap_steps, 8 * numba.get_num_threads(), st["pos"], st["quat"], st["vel"], st["Lb"], st["mass"], st["inertia"],
                    st["inv_mass"], st["inv_inertia"], st["reach"], st["box_c"], st["box_h"],
                    st["body_mat"], st["force"], st["torque"], st["Rm"], st["vpred"],
                    st["wpred"], st["active"], st["was_active"], st["pos_build"], st["quat_build"],
                    st["near_list"], st["pair_body"], st["sph_first"], st["sph_body"], st["sph_off"], st["sph_rad"],
                    st["sph_x"], st["sph_force"], st["sph_point"], st["params"], st["pl_point"],
                    st["pl_normal"], st["pl_mat"], st["shear_pl"], st["has_mesh"], st["mesh"],
                    st["feat_mat"], st["cand_counts"], st["cand_tris"], st["msh_key"], st["msh_shear"],
                    st["mscr"], st["pairs"], st["pcount"], st["jcount"], st["jlist"], st["pair_shear"], st["pair_f"],
                    st["pair_mi"], st["pair_mj"], st["pair_q"], st["bout"], st["bstat"], st["imp_state"],
                    st["impacts"], st["n_impacts"], st["diss_total"], st["pe_ref"],
                    rec["time"], rec["pos"], rec["quat"], rec["vel"], rec["w"], rec["fn"], rec["ft"],
                    rec["def"], rec["ke"], rec["el"], rec["pe"], rec["diss"], rec["sf"], rec["sp"],
                    record_contacts)
                done += steps
                t += steps * dt
                for k in frames:
                    if k in rec and (k not in ("sf", "sp") or record_contacts):
                        frames[k].append(rec[k][:got])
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
                    st["impacts"] = np.concatenate([st["impacts"], np.zeros_like(st["impacts"])], axis=1)
                if status == E.REBUILD:
                    self._rebuild(st)
                if until_rest and status == E.OK:
                    ke = sum(float(E.kinetic_energy(b, st["vel"], st["Lb"], st["mass"], st["inertia"]))
                             for b in range(B))
                    if ke < rest_energy:
                        stopped_at_rest = True
                        break
        finally:
            numba.set_num_threads(old_threads)
        self.time = t
        return self._trajectory(st, frames, record_contacts, dt, stride, stopped_at_rest)

    def settle(self, *, max_time=3.0, rest_energy=None, **kwargs) -> Trajectory:
        """Run until the bodies are at rest (total kinetic energy below ``rest_energy``
        J, default 1e-7 J per kg of bodies and m/s^2 of gravity) or ``max_time`` s."""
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
            from . import scene_engine as E

            E.rotations(self._state["quat"], self._state["Rm"])
            E.world_spheres(self._state["pos"], self._state["Rm"], self._state["sph_body"],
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
        idx = self.add_body(body, (xy[0], xy[1], z), orientation=q, material=material, velocity=velocity)
        if keep is not None:  # carry the settled state of the others
            for k, inst in enumerate(self.instances[:-1]):
                inst.position = keep["pos"][k].copy()
                inst.orientation = keep["quat"][k].copy()
                inst.velocity = keep["vel"][k].copy()
                Rk = _quat.to_matrix(keep["quat"][k])
                inst.angular_velocity = Rk @ (keep["Lb"][k] / keep["inertia"][k])
        return idx

    # ------------------------------------------------------------ results
    def _first_frame(self, st, record_contacts):
        from . import scene_engine as E

        B = st["pos"].shape[0]
        E.rotations(st["quat"], st["Rm"])
        w = np.einsum("bij,bj->bi", st["Rm"], st["Lb"] / st["inertia"])
        ke = np.array([E.kinetic_energy(b, st["vel"], st["Lb"], st["mass"], st["inertia"]) for b in range(B)])
        pe = -st["mass"] * np.sum((st["pos"] - st["pe_ref"]) * self.gravity, axis=1)  # no BLAS call
        fr = {"time": [np.array([self.time])], "pos": [st["pos"].copy()[None]], "quat": [st["quat"].copy()[None]],
              "vel": [st["vel"].copy()[None]], "w": [w[None]], "fn": [st["bout"][None, :, E.O_FN].copy()],
              "ft": [np.linalg.norm(st["bout"][None, :, E.O_FTX:E.O_FTZ + 1], axis=2)],
              "def": [st["bout"][None, :, E.O_D].copy()], "ke": [ke[None]],
              "el": [st["bout"][None, :, E.O_EL].copy()], "pe": [pe[None]], "diss": [st["diss_total"][None].copy()],
              "sf": [], "sp": []}
        if record_contacts:
            on = st["active"][st["sph_body"]][:, None] != 0
            fr["sf"].append(np.where(on, st["sph_force"], 0.0)[None])
            fr["sp"].append(st["sph_point"].copy()[None])
        return fr

    def _trajectory(self, st, frames, record_contacts, dt, stride, at_rest):
        from . import scene_engine as E
        from .results import Impact

        cat = {k: np.concatenate(v) for k, v in frames.items() if v}
        B = st["pos"].shape[0]
        impacts = []
        for b in range(B):
            mat = st["mats"][st["body_mat"][b]]
            rows = []
            n_imp = int(st["n_impacts"][b])
            for k in range(n_imp):
                row = st["impacts"][b, k]
                last_open = (k == n_imp - 1) and st["imp_state"][b, 0] == 1.0
                vin = float(max(row[E.I_VIN], 0.0))
                vout = 0.0 if last_open and at_rest else float(max(row[E.I_VOUT], 0.0))
                absorbed = float(row[E.I_D1] - row[E.I_D0])
                rows.append(Impact(
                    index=k, t_start=float(row[E.I_TSTART]), t_end=float(row[E.I_TEND]),
                    peak_normal_force=float(row[E.I_PEAKF]),
                    contact_time=float(row[E.I_TEND] - row[E.I_TSTART]),
                    max_deformation=float(row[E.I_MAXDEF]), impact_speed=vin, rebound_speed=vout,
                    restitution=vout / vin if vin > 0 else 0.0, absorbed_energy=absorbed,
                    impact_point_body=[float(row[E.I_PX]), float(row[E.I_PY]), float(row[E.I_PZ])],
                    peak_tangential_force=float(row[E.I_PEAKFT]),
                    bruise_volume=(None if mat.bruise_susceptibility is None
                                   else float(mat.bruise_susceptibility * max(absorbed, 0.0)))))
            impacts.append(rows)
        kw = {}
        if record_contacts:
            sf, sp = cat["sf"], cat["sp"]
            touching = np.any(sf != 0.0, axis=2)
            kw["contact_offsets"] = np.concatenate([[0], np.cumsum(touching.sum(axis=1))]).astype(np.int64)
            fr, sph = np.nonzero(touching)
            body = st["sph_body"][sph]
            kw["contact_body"] = body.astype(np.int64)
            kw["contact_sphere"] = (sph - st["sph_first"][body]).astype(np.int64)
            kw["contact_point"] = sp[fr, sph]
            kw["contact_force"] = sf[fr, sph]
        lim = st["limits"]
        params = {"contact": self.contact, "dt": dt, "record_every": dt * stride, "skin": st["skin"],
                  "dt_critical": lim.critical, "contact_time_hertz": lim.contact_time,
                  "impact_speed_expected": st["speed"], "gravity": self.gravity.tolist(),
                  "n_spheres": int(st["sph_x"].shape[0]), "n_bodies": B, "at_rest": bool(at_rest),
                  "neighbour_builds": int(st["n_builds"]), "n_planes": len(self.planes),
                  "n_mesh_faces": int(sum(m.n_faces for m in self.meshes))}
        return Trajectory(
            bodies=[i.template for i in self.instances], time=cat["time"], position=cat["pos"],
            orientation=cat["quat"], velocity=cat["vel"], angular_velocity=cat["w"],
            normal_force=cat["fn"], tangential_force=cat["ft"], deformation=cat["def"],
            kinetic_energy=cat["ke"], elastic_energy=cat["el"], dissipated_energy=cat["diss"],
            potential_energy=cat["pe"], impacts=impacts,
            surfaces=[{"point": p.point.copy(), "normal": p.normal.copy()} for p in self.planes],
            meshes=[{"name": m.name, "vertices": m.vertices.copy(), "faces": m.faces.copy()}
                    for m in self.meshes],
            params=params, name=self.name, **kw)


def _rec_buffers(n, B, S):
    return {"time": np.zeros(n), "pos": np.zeros((n, B, 3)), "quat": np.zeros((n, B, 4)),
            "vel": np.zeros((n, B, 3)), "w": np.zeros((n, B, 3)), "fn": np.zeros((n, B)),
            "ft": np.zeros((n, B)), "def": np.zeros((n, B)), "ke": np.zeros((n, B)),
            "el": np.zeros((n, B)), "pe": np.zeros((n, B)), "diss": np.zeros((n, B)),
            "sf": np.zeros((n if S else 1, max(S, 1), 3)), "sp": np.zeros((n if S else 1, max(S, 1), 3))}


def _mesh_scratch(cap):
    """Per-thread scratch rows of the mesh contacts of one sphere (``cap`` >= its candidates)."""
    import numba

    from .scene_engine import MAX_MESH_CONTACTS

    T = numba.config.NUMBA_NUM_THREADS
    return (np.empty((T, cap, 8)), np.empty((T, cap), np.int32), np.empty((T, cap, 2), np.int64),
            np.empty((T, cap)), np.empty((T, cap, 3)), np.empty((T, cap, 3)),
            np.empty((T, MAX_MESH_CONTACTS, 3)))


def _merge_meshes(meshes):
    from .meshsurface import MeshSurface

    verts, faces, off = [], [], 0
    for m in meshes:
        verts.append(m.vertices)
        faces.append(m.faces + off)
        off += len(m.vertices)
    return MeshSurface(np.concatenate(verts), np.concatenate(faces), material=meshes[0].material,
                       name="+".join(m.name for m in meshes))


def _face_owner(meshes, merged):
    """(F,) index of the mesh each face of ``merged`` came from (by vertex range)."""
    ends = np.cumsum([len(m.vertices) for m in meshes])
    return np.searchsorted(ends, merged.faces[:, 0], side="right")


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
