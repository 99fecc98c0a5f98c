"""Running the DEM engine: the kernel state of a drop or a scene, the neighbour lists, and
the chunked call of the step kernel (:mod:`msm.dem.engine`).

:func:`engine_state` flattens bodies, planes, meshes, a material-pair table and
curvature tables into the arrays of the kernel (one dict); :func:`rebuild` makes the
Verlet lists; :func:`start` evaluates the forces of the first state; :func:`advance`
runs a chunk of steps and returns what it recorded.  ``msm.drop`` (one body, one
plane) and ``msm.Scene`` both build their state here and run it through
:func:`advance`; what each reports is its own (:mod:`msm.dem.drop`,
:mod:`msm.dem.trajectory`).
"""
from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["engine_state", "rebuild", "start", "advance", "first_frame", "rec_buffers"]

# the kernel arguments taken from the state dict, in the order of engine.steps_*
STATE_KEYS = ("pos", "quat", "vel", "Lb", "mass", "inertia", "inv_mass", "inv_inertia", "reach", "box_c",
              "box_h", "body_mat", "force", "torque", "Rm", "vpred", "wpred", "active", "was_active",
              "pos_build", "quat_build", "near_list", "pair_body",
              "sph_first", "sph_body", "sph_off", "sph_rad", "sph_x", "sph_d", "sph_force", "sph_point",
              "params", "pl_point", "pl_normal", "pl_mat", "shear_pl", "pl_near",
              "has_mesh", "mesh", "feat_mat", "cand_counts", "cand_tris", "msh_key", "msh_shear", "mscr",
              "pairs", "pcount", "jcount", "jlist", "pair_shear", "pair_f", "pair_mi", "pair_mj", "pair_q",
              "bout", "bstat", "imp_state", "impacts", "n_impacts", "diss_total", "pe_ref",
              "curv_idx", "curv", "curv_k", "curv_state", "ev")
REC_KEYS = ("time", "pos", "quat", "vel", "w", "fn", "ft", "def", "ke", "el", "pe", "diss", "sf", "sp")
# impact rows per body (the table grows when a body needs more; msm.dem.layout: the table is
# (rows, B, N_IMPACT), so only the rows some body has reached are ever touched).  257 was chosen for
# the former (B, rows, N_IMPACT) table, where 256 rows put every body's open row 2^15 bytes apart,
# in the same few cache sets (issue 17); it is kept so a run's overflow point is what it was
IMPACT_CAPACITY = 257


def rotations(quat, Rm):
    """:func:`msm.dem.kernels.rotations` from Python without a numba dispatch (a process's first
    costs ~0.45 s, most of a warm ``msm drop``): the kernels' own ``rotation_matrix`` source run
    on the arrays, elementwise, so the same operations in the same order give the same bits."""
    from .kernels import rotation_matrix

    Rm[...] = np.stack(rotation_matrix.py_func(quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]),
                       axis=-1).reshape(Rm.shape)


@functools.lru_cache(maxsize=1)
def _no_mesh():
    """The stand-in mesh of a scene without one: a triangle 1e9 m away that no kernel reads
    (``has_mesh`` False); built once a process (its grid took ~0.4 ms of every drop)."""
    from .meshsurface import MeshSurface

    return MeshSurface([[1e9, 1e9, 1e9], [1e9 + 1, 1e9, 1e9], [1e9, 1e9 + 1, 1e9]], [[0, 1, 2]])


def engine_state(bodies, positions, quaternions, velocities, angular_velocities, *, body_mat, params,
                 planes=(), pl_mat=(), meshes=(), mesh_mat=(), curvatures=None, law=0, skin=0.0,
                 ref_normal=(0.0, 0.0, 1.0), plane_motion=None):
    """The kernel state (a dict of arrays) of bodies against planes and meshes.

    bodies : list of MultiSphere (one per instance); positions, velocities,
    angular_velocities (B, 3) world (m, m/s, rad/s); quaternions (B, 4) x, y, z, w.
    body_mat (B,) int: index of the body's material in ``params`` (M, M, N_PARAMS);
    planes: list of (point (3,), normal (3,)) with their material indices ``pl_mat``;
    meshes: list of MeshSurface with ``mesh_mat``; curvatures: None or a list (B,) of
    ``ContactCurvature`` or None (the merged plane contact of that body); law: the
    contact-law code; skin: the Verlet margin (m; 0 without neighbour lists);
    ref_normal (3,): the direction of the centre-of-mass speeds of the impact table;
    plane_motion: None or a list, one per plane, of (motion, center (3,), velocity)
    (msm.dem.surface_motion: the planes are sampled per chunk; a mesh's ``velocity``
    attribute is its surface field).
    """
    from . import engine as E
    from .meshsurface import MeshSurface
    from .state import flatten_bodies

    st = flatten_bodies(bodies, positions, quaternions, velocities, angular_velocities,
                        n_planes=max(len(planes), 1), impact_capacity=IMPACT_CAPACITY)
    B = len(bodies)
    S = int(st["sph_first"][-1])
    del st["shear"]
    st["imp_state"] = np.zeros((B, E.N_IMP_STATE))
    st["reach"] = st.pop("bound_r")
    st["inv_mass"] = 1.0 / st["mass"]
    st["inv_inertia"] = 1.0 / st["inertia"]
    # body-frame bounding box of each body's spheres (and true shape): centre and half extents (m)
    first = st["sph_first"][:-1]
    lo = np.minimum.reduceat(st["sph_off"] - st["sph_rad"][:, None], first, axis=0)
    hi = np.maximum.reduceat(st["sph_off"] + st["sph_rad"][:, None], first, axis=0)
    curv_idx = np.full(B, -1, np.int64)
    tables, ks = [], []
    # one copy of each distinct table, shared by the bodies that carry it (a box of 400 copies of
    # one apple held 400 copies, 34 MB, and each body's lookups missed the cache: issue 13)
    index_of = {}
    for b, c in enumerate(curvatures or [None] * B):
        if c is None:
            continue
        t = c.kernel_table()
        if tables and t.shape[1:] != tables[0].shape[1:]:
            raise ValueError("all curvature tables of a run must share one grid (msm.dem.curvature)")
        key = (t.shape, t.tobytes())
        if key not in index_of:
            index_of[key] = len(tables)
            ks.append(t.shape[0])
            tables.append(np.concatenate([t, np.zeros((4 - t.shape[0],) + t.shape[1:])]) if t.shape[0] < 4 else t)
        curv_idx[b] = index_of[key]
        if c.point is not None:  # the true shape may reach past the spheres
            pts = c.point.reshape(-1, 3)
            lo[b] = np.minimum(lo[b], pts.min(axis=0))
            hi[b] = np.maximum(hi[b], pts.max(axis=0))
            st["reach"][b] = max(st["reach"][b], float(np.linalg.norm(pts, axis=1).max()))
    st["curv_idx"] = curv_idx
    st["curv"] = np.ascontiguousarray(np.array(tables, float)) if tables else np.zeros((1, 4, 2, 2))
    st["curv_k"] = np.array(ks if ks else [1], np.int64)
    st["curv_state"] = np.zeros((B, max(len(planes), 1)))
    st["box_c"] = np.ascontiguousarray(0.5 * (lo + hi))
    st["box_h"] = np.ascontiguousarray(0.5 * (hi - lo))
    st["body_mat"] = np.asarray(body_mat, np.int64)
    st["sph_body"] = np.repeat(np.arange(B), np.diff(st["sph_first"])).astype(np.int64)
    st["Rm"] = np.empty((B, 3, 3))
    st["vpred"] = np.zeros((B, 3))
    st["wpred"] = np.zeros((B, 3))
    st["active"] = np.zeros(B, np.int8)
    st["was_active"] = np.ones(B, np.int8)
    st["near_list"] = np.zeros(B, np.int8)
    st["pair_body"] = np.zeros(B, np.int8)
    st["sph_x"] = np.zeros((S, 3))
    st["sph_d"] = np.zeros((S, 3))
    st["shear_pl"] = np.zeros((S, len(planes), E.N_HIST))
    st["pl_near"] = np.ones((B, max(len(planes), 1)), np.int8)  # (B, P): the body's box reached plane p
    st["pl_point"] = np.array([p for p, _ in planes], float).reshape(-1, 3)
    st["pl_normal"] = np.array([n for _, n in planes], float).reshape(-1, 3)
    st["pl_mat"] = np.asarray(pl_mat, np.int64).reshape(-1)
    st["params"] = np.ascontiguousarray(params, float)
    if meshes:
        mesh = meshes[0] if len(meshes) == 1 else _merge_meshes(meshes)
        owner = _face_owner(meshes, mesh)
        face_mat = np.asarray(mesh_mat, np.int64)[owner]
        st["has_mesh"] = True
    else:
        mesh = _no_mesh()
        face_mat = np.zeros(1, np.int64)
        st["has_mesh"] = False
    vface = np.zeros(len(mesh.vertices), np.int64)
    vface[mesh.faces[:, ::-1].reshape(-1)] = np.repeat(np.arange(len(mesh.faces)), 3)
    nf = max(len(mesh.faces), len(mesh.edges), len(mesh.vertices))
    feat = np.zeros((3, nf), np.int64)
    feat[0, :len(mesh.faces)] = face_mat
    feat[1, :len(mesh.edges)] = face_mat[mesh.edge_faces[:, 0]]
    feat[2, :len(mesh.vertices)] = face_mat[vface]
    own = np.zeros(len(mesh.faces), np.int64) if not meshes else owner
    feat_owner = np.zeros((3, nf), np.int64)  # the mesh surface of each feature (contact events)
    feat_owner[0, :len(mesh.faces)] = own
    feat_owner[1, :len(mesh.edges)] = own[mesh.edge_faces[:, 0]]
    feat_owner[2, :len(mesh.vertices)] = own[vface]
    st["mesh_obj"] = mesh
    st["mesh"] = mesh.arrays
    st["feat_mat"] = feat
    st["cand_counts"] = np.zeros(S + 1, np.int64)
    st["cand_tris"] = np.zeros(0, np.int64)
    slots = E.MAX_MESH_CONTACTS if st["has_mesh"] else 1  # (one unused slot a sphere without a mesh)
    st["msh_key"] = np.full((S, slots, 2), -1, np.int64)
    st["msh_shear"] = np.zeros((S, slots, E.N_HIST))
    st["mscr"] = _mesh_scratch(E.MAX_MESH_CONTACTS)
    st["pairs"] = np.zeros((0, 2), np.int32)
    st["pair_shear"] = np.zeros((0, E.N_HIST))
    _empty_pairs(st, S)
    st["blk"] = schedule(st)
    st["bout"] = np.zeros((B, E.N_OUT))
    st["bstat"] = np.zeros(B, np.int64)
    st["diss_total"] = np.zeros(B)
    st["pos_build"] = st["pos"].copy()
    st["quat_build"] = st["quat"].copy()
    st["law"] = int(law)
    st["skin"] = float(skin)
    st["ref_normal"] = np.asarray(ref_normal, float).reshape(3)
    st["buffers"] = [None, None]
    st["n_builds"] = 0
    _motion_state(st, planes, plane_motion, meshes, owner if meshes else None, feat.shape[1], mesh)
    from .events import allocate

    allocate(st, len(planes) + len(meshes) + 2, feat_owner=feat_owner)
    sleep_state(st)
    pack_bodies(st)
    return st


# the per-body float arrays of two or more columns packed into one (B, K) block (issue 17: the
# scene's cost per clump-step grew 2x from 1000 to 10,000 clumps with the same instructions: each
# clump-step touched a row of ~30 separate per-body arrays, 30 streams of cache lines, more than
# the prefetcher follows), in the order a step reads them.  The Python layer keeps each array's
# name and shape (``st[k]``, a view of its columns); the kernels get ``st["wide"][k]``, the same
# memory as a C-contiguous (B, K) array starting at the array's first column (a row of it runs on
# into the next arrays' columns, which the kernels never index: they index only the array's own
# columns), so their argument types, their code and the built kernel's signature are those of
# separate arrays.  (Views of the columns, numba's 'A' layout, cost 15% at 1000 clumps: a
# multiply and a stride register per index.)  The 1-D arrays (mass, reach ...) stay separate (a
# C-contiguous 1-D array cannot be strided), and ``curv_state``, whose width the kernel reads.
# Nothing may replace a packed array: write into it (``st[k][...] = ...``)
PACKED = ("pos", "vel", "quat", "Lb", "force", "torque", "Rm", "inertia", "inv_inertia", "vpred",
          "wpred", "box_c", "box_h", "bout", "imp_state", "pe_ref", "pos_build", "quat_build")


def pack_bodies(st):
    """Put the :data:`PACKED` arrays of ``st`` side by side in one 64-byte aligned block of B rows
    of K float64 (K a whole number of cache lines and of 3: ``Rm``'s wide view is (B, K / 3, 3)),
    values kept: ``st[k]`` a view of its columns, ``st["wide"][k]`` the kernels' view."""
    B = st["pos"].shape[0]
    widths = [math.prod(st[k].shape[1:]) for k in PACKED]
    K = -(-sum(widths) // 24) * 24
    raw = np.zeros((B + 1) * K + 8)  # (a row of padding: the last row's wide views run into it)
    a = (-raw.ctypes.data % 64) // 8
    flat = raw[a:a + (B + 1) * K]
    blk = flat[:B * K].reshape(B, K)
    wide = {}
    c = 0
    for k, w in zip(PACKED, widths):
        old = st[k]
        if old.ndim == 2:
            v = blk[:, c:c + w]
            wide[k] = flat[c:c + B * K].reshape(B, K)
        else:  # Rm (B, 3, 3): splitting the row's contiguous columns is a view
            v = blk[:, c:c + w].reshape(old.shape)
            wide[k] = flat[c:c + B * K].reshape(B, K // 3, 3)
        v[...] = old
        st[k] = v
        c += w
    st["body_block"] = blk
    st["body_raw"] = raw  # what every packed view's .base is (check_packed)
    st["wide"] = wide


def kernel_arg(st, k):
    """The state's array ``k`` as the kernels take it (a packed one's wide view, :func:`pack_bodies`;
    :func:`check_packed` first, once per kernel call)."""
    return kernel_args(st, (k,))[0]


def kernel_args(st, keys):
    """:func:`kernel_arg` of each of ``keys``, as a list (one look-up of the wide views for all:
    a step kernel's call takes ~66 arrays)."""
    wide = st.get("wide", {})
    return [wide[k] if k in wide else st[k] for k in keys]


def check_packed(st):
    """Pack the state again when a packed array no longer lies in its wide view's memory (a copy of
    the state: ``copy.deepcopy`` and pickling copy each view on its own; or an array replaced):
    the arrays as the Python layer holds them are the state, copied into a new block."""
    w = st.get("wide")
    if not w:
        return
    raw = st.get("body_raw")
    # numpy gives a view the buffer's owner as its base, so a packed array and its wide view both
    # have ``raw``: a copy (deepcopy, pickle) or a replaced array has another base (or none)
    if raw is None or not all(st[k].base is raw and w[k].base is raw for k in PACKED):
        pack_bodies(st)


def sleep_state(st, *, sleep=False, sleep_speed=0.0, sleep_steps=1, rest_speed2=None):
    """The arrays of sleeping bodies and adaptive recording (issue 14; ``sld`` of
    :func:`msm.dem.engine._body_range`), made once per state and set per run.

    sleep: bodies may sleep; sleep_speed (m/s): the speed of a body's points below which it
    counts as quiet, for ``sleep_steps`` steps before it sleeps; rest_speed2 (B,) m^2/s^2: the
    squared speed below which a touching body's frame need not be kept (adaptive recording).
    Without ``sleep`` every body is woken."""
    B = st["pos"].shape[0]
    if "asleep" not in st:
        st["asleep"] = np.zeros(B, np.int8)
        st["sl_wake"] = np.zeros(B, np.int8)
        st["quiet"] = np.zeros(B, np.int64)
        st["sleep_v2"] = np.zeros(B)
        st["busy"] = np.zeros(B, np.int8)
        st["rec_v2"] = np.zeros(B)
        st["rec_ctl"] = np.ones(2, np.int64)
    if "lazy" not in st or st["lazy"].shape[0] != B:  # the free-flight runs' (first, end) step per body
        st["lazy"] = np.zeros((B, 2), np.int64)
    st["sleep_on"] = bool(sleep)
    st["sleep_n"] = np.int64(max(1, int(sleep_steps)))
    st["sleep_v2"][:] = float(sleep_speed) ** 2
    if rest_speed2 is not None:
        st["rec_v2"][:] = rest_speed2
    if not sleep:
        st["asleep"][:] = 0
        st["sl_wake"][:] = 0
        st["quiet"][:] = 0


def wake_all(st):
    """Wake every sleeping body (a force changed: gravity, a body added)."""
    st["asleep"][:] = 0
    st["sl_wake"][:] = 0
    st["quiet"][:] = 0


def _motion_state(st, planes, plane_motion, meshes, owner, nf, mesh):
    """The moving-surface arrays of the kernel (``motd``, msm.dem.surface_motion)."""
    from .surface_motion import linear_field

    P, B = len(planes), st["pos"].shape[0]
    pm = list(plane_motion) if plane_motion is not None else [(None, None, None)] * P
    specs = [(np.asarray(pt, float), np.asarray(nr, float), m, pt if c is None else c, v)
             for (pt, nr), (m, c, v) in zip(planes, pm)]
    msh_vel = np.array([linear_field(getattr(m, "velocity", None)) for m in meshes]).reshape(-1, 6)
    moving = any(m is not None or v is not None for _, _, m, _, v in specs) or bool(np.any(msh_vel))
    st["has_motion"] = bool(moving)
    st["pl_specs"] = specs
    st["pl_vel"] = np.zeros((P, 6))
    st["pl_tab"] = np.zeros((P, 1, 12))
    st["work_total"] = np.zeros(B)
    st["msh_vel"] = msh_vel if len(msh_vel) else np.zeros((1, 6))
    fs = np.zeros((3, nf), np.int64)
    if owner is not None:
        vface = np.zeros(len(mesh.vertices), np.int64)
        vface[mesh.faces[:, ::-1].reshape(-1)] = np.repeat(np.arange(len(mesh.faces)), 3)
        fs[0, :len(mesh.faces)] = owner
        fs[1, :len(mesh.edges)] = owner[mesh.edge_faces[:, 0]]
        fs[2, :len(mesh.vertices)] = owner[vface]
    st["feat_surf"] = fs
    # a rigid motion of the meshes: one motion (and reference point) shared by every mesh
    mov = [m for m in meshes if getattr(m, "motion", None) is not None]
    st["msh_moving"] = bool(mov)
    st["msh_spec"] = None
    st["msh_tab"] = np.zeros((1, 18))
    st["msh_pose"] = np.r_[np.eye(3).reshape(-1), np.zeros(9)]
    st["msh_c"] = np.zeros(3)
    st["sph_xm"] = np.zeros_like(st["sph_x"])
    if mov:
        m0 = mov[0]
        if len(mov) != len(meshes) or any(m.motion is not m0.motion or not np.allclose(m.center, m0.center)
                                          for m in meshes):
            raise ValueError("meshes with a rigid motion: every mesh of the scene must share one motion "
                             "object and reference point (center); give other moving surfaces as planes")
        if any(getattr(m, "velocity", None) is not None for m in meshes):
            raise ValueError("a mesh with a rigid motion cannot carry a surface velocity (Belt/Spin) too")
        st["has_motion"] = moving = True
        st["msh_spec"] = (m0.motion, np.asarray(m0.center, float))
        st["msh_c"] = np.asarray(m0.center, float).copy()
        st["msh_pose"] = mesh_table(st["msh_spec"], [0.0])[0]
        st["msh_build"] = st["msh_pose"].copy()
        st["msh_reach"] = 0.0
    if moving:
        place_planes(st, 0.0)


def _motion_samples(st, n, step0, dt, t_origin):
    """The plane table of global steps ``step0 + 1 .. step0 + n`` (times ``t_origin + k dt``), cut
    from the samples of an earlier chunk when it holds them (fewer steps where it ends), else
    sampled for ``MOTION_CHUNK_STEPS`` steps and kept.  Returns (times (n',), pl_tab (P, n', 12))."""
    from .surface_motion import MOTION_CHUNK_STEPS, plane_table

    c = st.get("motion_cache")
    if c is None or c[0] != t_origin or c[1] != dt or not (c[2] <= step0 < c[2] + len(c[3])):
        k = step0 + np.arange(1, MOTION_CHUNK_STEPS + 1)
        times = t_origin + dt * k
        tab = plane_table(st["pl_specs"], times).reshape(len(st["pl_specs"]), len(times), 12)
        c = st["motion_cache"] = (t_origin, dt, step0, times, tab)
    a = step0 - c[2]
    b = min(a + n, len(c[3]))
    return c[3][a:b], np.ascontiguousarray(c[4][:, a:b])


def mesh_table(spec, times):
    """(K, 18) poses of the moving mesh at ``times``: R row-major (9), origin ``c + d`` (3),
    and its velocity field V (3), W (3) (the point at ``x`` moves at ``V + W x x``)."""
    motion, c = spec
    smp = motion.sample(np.asarray(times, float))
    o = c + smp.d
    V = smp.v - np.cross(smp.w, o)
    return np.ascontiguousarray(np.hstack([smp.R.reshape(-1, 9), o, V, smp.w]))


def _mesh_frame(st, x):
    """Sphere centres ``x`` (S, 3) in the moving mesh's frame at its current pose."""
    R = st["msh_pose"][:9].reshape(3, 3)
    return np.ascontiguousarray(st["msh_c"] + (x - st["msh_pose"][9:12]) @ R)


def _mesh_drift(st, tab):
    """Largest displacement (m) of a moving mesh's frame, seen by any sphere, from the pose at
    the last list build over the poses ``tab`` (K, 18): |o - o_b| + ||R - R_b||_F L."""
    b = st["msh_build"]
    dR = np.linalg.norm(tab[:, :9] - b[:9], axis=1)
    return float(np.max(np.linalg.norm(tab[:, 9:12] - b[9:12], axis=1) + dR * st["msh_reach"]))


def place_planes(st, t):
    """Put the planes of a state with moving surfaces at their pose of time ``t`` (s)."""
    from .surface_motion import plane_table

    if not st.get("has_motion") or not st["pl_specs"]:
        return
    tab = plane_table(st["pl_specs"], [t])
    st["pl_point"][:] = tab[:, 0, 0:3]
    st["pl_normal"][:] = tab[:, 0, 3:6]
    st["pl_vel"][:] = tab[:, 0, 6:12]


def schedule(st):
    """The order of a step's passes with sphere pairs (``st["blk"]``, the step kernel's last
    argument), which the serial kernel runs for every step of a chunk in one call: (body_id
    (B,), pair_id (NPR,), seq_body (L,), seq_phase (L,), seq_pairs (L,)), int64, L = B + the
    bodies with pairs.  ``seq_body[i]`` does pass ``seq_phase[i]`` (0: pass 1, and pass 3 of a
    body without pairs; 1: pass 3) once the pairs ``pair_id[:seq_pairs[i]]`` have had their
    pass 2: every body's pass 1, then every pair, then the pass 3 of the bodies with pairs (a
    pair needs the pass 1 of both bodies, a body's pass 3 every pair it is in).  The parallel
    kernel takes ``body_id`` and ``pair_id`` in chunks, pass by pass.

    (Tried and not kept: blocks of ~256 sub-spheres in Morton order, each block's pass 1, the
    pairs it completes and the pass 3 it makes ready, bit-identical.  Simulated by callgrind on
    the 400-apple vibration box it halved the kernel's L2 read misses, but it ran 1-8% slower on
    the 100- and 400-apple boxes and the 1000-apple bin, side by side at load 1: README.)"""
    B = st["pos"].shape[0]
    npr = len(st["pairs"])
    ident = np.arange(B, dtype=np.int64)
    pb = np.flatnonzero(st["pair_body"]).astype(np.int64)
    return (ident, np.arange(npr, dtype=np.int64), np.concatenate([ident, pb]),
            np.repeat(np.array([0, 1], np.int64), [B, len(pb)]),
            np.repeat(np.array([0, npr], np.int64), [B, len(pb)]))


def _empty_pairs(st, S):
    st["pcount"] = np.zeros(S + 1, np.int64)
    st["jcount"] = np.zeros(S + 1, np.int64)
    st["jlist"] = np.zeros(0, np.int64)
    for k in ("pair_f", "pair_mi", "pair_mj"):
        st[k] = np.zeros((0, 3))
    from .engine import N_Q

    st["pair_q"] = np.zeros((0, N_Q))


# the adaptive list skin (``st["skin_auto"]``, Scene.run's default skin): what a rebuild costs, in
# listed pair-steps per sub-sphere (the 1000-apple bin: a rebuild ~7 ms for 5000 sub-spheres, a pair
# out of contact ~50 ns a step in pass 2 and the gather of pass 3), and the smallest fraction of the
# largest skin a list takes
REBUILD_PAIR_STEPS = 30.0
MIN_SKIN_FRACTION = 0.1


def centre_reach(st):
    """(B,) the largest distance of a body's sub-sphere centres from its own (m): how far its
    turning moves what the lists hold (:func:`msm.dem.engine._rebuild_due`)."""
    return np.sqrt(np.maximum.reduceat(np.sum(st["sph_off"] ** 2, axis=1), st["sph_first"][:-1]))


def list_skin(st, gap2):
    """The skin (m) of the lists about to be built: ``st["skin"]``, or with ``st["skin_auto"]``
    the skin ``s`` that balances the listed pairs out of contact (about ``n_free s / skin``)
    against the rebuilds (one per ``s / (2 v dt)`` steps, ``v`` the fastest body's sub-sphere
    centres' speed, ``|v| + r_c |w|``, :func:`centre_reach`):
    ``s = sqrt(2 REBUILD_PAIR_STEPS S v dt skin / n_free)`` within [MIN_SKIN_FRACTION, 1] x ``st["skin"]``; ``gap2`` (n,): ``|x_i - x_j|^2 - (r_i + r_j)^2`` of
    the pairs of the largest skin (n_free: those >= 0).  Any skin gives the same results (a
    pair out of reach adds nothing, and the lists are rebuilt before a sphere can move
    ``skin / 2``), only the cost differs: a settling pile of five-sphere apples lists 21,000
    sphere pairs at 7.5 mm, 6,100 at 1.5 mm, 3,300 touching; a sparse scene keeps the largest.
    Moving surfaces keep the fixed skin (a sleeping body near one wakes within the skin)."""
    skin = st["skin"]
    if not st.get("skin_auto") or skin <= 0.0 or not len(gap2):
        return skin
    n_free = int(np.count_nonzero(gap2 >= 0.0))
    if n_free == 0:
        return skin
    w2 = np.sum((st["Lb"] * st["inv_inertia"]) ** 2, axis=1)  # |w|: the body frame's, the same length
    v = float(np.max(np.sqrt(np.sum(st["vel"] ** 2, axis=1)) + centre_reach(st) * np.sqrt(w2)))
    S = st["sph_x"].shape[0]
    s = math.sqrt(2.0 * REBUILD_PAIR_STEPS * S * v * st["skin_dt"] * skin / n_free)
    return float(min(skin, max(MIN_SKIN_FRACTION * skin, s)))


def rebuild(st):
    """Verlet lists for the current positions: sphere pairs (history merged), mesh candidates."""
    from . import engine as E
    from .meshsurface import mesh_candidates_kernel
    from .neighbors import find_pairs, sphere_pairs_of_bodies

    rotations(st["quat"], st["Rm"])
    check_packed(st)
    E.world_spheres(kernel_arg(st, "pos"), kernel_arg(st, "Rm"), st["sph_body"], st["sph_off"], st["sph_x"])
    B = st["pos"].shape[0]
    S = st["sph_x"].shape[0]
    skin = st["skin"]
    near = np.zeros(B, np.int8)
    pairs = np.zeros((0, 2), np.int32)
    if B > 1:
        bp, st["buffers"][0] = find_pairs(np.ascontiguousarray(st["pos"]), st["reach"], np.arange(B), skin,
                                          buffer=st["buffers"][0])
        if len(bp):  # the sphere pairs of the body pairs (the same list as find_pairs of their spheres)
            sp, st["buffers"][1] = sphere_pairs_of_bodies(bp, st["sph_first"], st["sph_x"], st["sph_rad"], skin,
                                                          buffer=st["buffers"][1])
            pairs = sp.copy()
    if st.get("skin_auto") and len(pairs):
        # (the columns gathered by index arrays of the platform's int: a gather by int32 converts
        # its index on every call; the same values as x[pairs[:, 0]] and its kin, half the time)
        x, r = st["sph_x"], st["sph_rad"]
        pi, pj = pairs[:, 0].astype(np.intp), pairs[:, 1].astype(np.intp)
        ri, rj = r.take(pi), r.take(pj)
        dx = x[:, 0].take(pj) - x[:, 0].take(pi)
        dy = x[:, 1].take(pj) - x[:, 1].take(pi)
        dz = x[:, 2].take(pj) - x[:, 2].take(pi)
        d2 = dx * dx + dy * dy + dz * dz
        skin = list_skin(st, d2 - (ri + rj) ** 2)
        if skin < st["skin"]:  # the pairs of the smaller skin (those find_pairs gives with it)
            cut = (ri + skin) + rj
            pairs = np.ascontiguousarray(pairs[d2 < cut * cut])
    st["list_skin"] = skin
    # the pairs that stay in the list keep their springs and their slots of the last step: what
    # a sleeping body's neighbour reads of them before pass 2 (``_partners_quiet``: is every body
    # it touches quiet?) and a pair of two sleepers keeps unevaluated.  (Zeroed slots let a body
    # fall asleep at the first step after a rebuild beside a body still moving, so the run
    # depended on when the lists were rebuilt, i.e. on the skin; without sleep nothing reads a
    # slot before pass 2 rewrites it.)
    npairs = len(pairs)
    new = {k: np.zeros((npairs,) + st[k].shape[1:]) for k in ("pair_shear", "pair_f", "pair_mi", "pair_mj", "pair_q")}
    old = st["pairs"]
    if len(old) and npairs:
        ko = old[:, 0].astype(np.int64) * S + old[:, 1]
        kn = pairs[:, 0].astype(np.int64) * S + pairs[:, 1]
        at = np.minimum(np.searchsorted(ko, kn), len(ko) - 1)
        hit = np.flatnonzero(ko[at] == kn)  # the new rows that were listed, and their old rows
        was = at[hit]
        for k, a in new.items():
            if st[k].shape[0] == len(old):
                a[hit] = st[k].take(was, axis=0)
    st["pairs"] = np.ascontiguousarray(pairs)
    st.update(new)
    st["pcount"] = np.concatenate([[0], np.cumsum(np.bincount(pairs[:, 0], minlength=S))]).astype(np.int64)
    # the rows by j, stably (np.argsort(pairs[:, 1], kind="stable"), a fifth of its time: one sort of
    # the keys j << 32 | row, all distinct)
    order = (pairs[:, 1].astype(np.int64) << 32) | np.arange(npairs, dtype=np.int64)
    order.sort()
    st["jcount"] = np.concatenate([[0], np.cumsum(np.bincount(pairs[:, 1], minlength=S))]).astype(np.int64)
    st["jlist"] = order & 0xFFFFFFFF
    pair_body = np.zeros(B, np.int8)
    if npairs:
        pair_body[st["sph_body"][pairs.reshape(-1)]] = 1
    st["pair_body"] = pair_body
    near[pair_body != 0] = 1
    if st["has_mesh"]:
        cc = st["cand_counts"]
        cap = max(16, len(st["cand_tris"]), 2 * S)
        xm = st["sph_x"]
        if st.get("msh_moving"):  # the candidates of a moving mesh: in its frame
            xm = _mesh_frame(st, xm)
            st["msh_build"] = st["msh_pose"].copy()
            st["msh_reach"] = float(np.max(np.linalg.norm(st["sph_x"] - st["msh_pose"][9:12], axis=1))) + skin
        rad, sub = st["sph_rad"], None
        if not st.get("msh_moving"):
            # the bodies first: a sphere within r + skin of a triangle lies in a body whose centre is
            # within reach + skin of it (reach >= |offset| + r); only their spheres are looked up (a
            # bin of 1000 apples: a fifth of them; 4.7 -> ~1 ms a rebuild, the same candidates)
            bc = np.zeros(B + 1, np.int64)
            mesh_candidates_kernel(np.ascontiguousarray(st["pos"]), st["reach"] * (1.0 + 1e-9) + 1e-12, skin,
                                   st["mesh"], bc, np.empty(0, np.int64))  # (counts only: nothing fits)
            sub = np.flatnonzero((bc[1:] != 0)[st["sph_body"]])
            xm, rad = np.ascontiguousarray(xm[sub]), np.ascontiguousarray(rad[sub])
            cs = np.zeros(len(sub) + 1, np.int64)
        while True:
            tris = np.empty(cap, np.int64)
            n = int(mesh_candidates_kernel(xm, rad, skin, st["mesh"], cc if sub is None else cs, tris))
            if n <= cap:
                break
            cap = int(1.25 * n) + 16
        if sub is not None:  # the CSR of every sphere
            per = np.zeros(S, np.int64)
            per[sub] = np.diff(cs)
            cc[0] = 0
            np.cumsum(per, out=cc[1:])
        st["cand_tris"] = tris[:n]
        per = np.diff(cc)
        near[st["sph_body"][per > 0]] = 1
        cap = max(E.MAX_MESH_CONTACTS, int(per.max()) if len(per) else 0)
        if st["mscr"][0].shape[1] < cap:
            st["mscr"] = _mesh_scratch(cap)
    st["near_list"] = near
    if npairs:  # a body meets at most its listed partners, the planes and the meshes until the next build
        from .events import ensure_slots

        bb = st["sph_body"][pairs.astype(np.int64)]
        key = np.sort(bb[:, 0] * B + bb[:, 1])  # the body pairs in contact range (np.unique: 6x the time)
        key = key[np.r_[True, key[1:] != key[:-1]]]
        n_part = np.bincount(key // B, minlength=B) + np.bincount(key % B, minlength=B)
        n_open = (st["ev"][0][:, :, 0] >= 0).sum(axis=1)
        ensure_slots(st, int((n_part + n_open).max()) + st["pl_point"].shape[0] + 4)
    st["blk"] = schedule(st)
    st["pos_build"][...] = st["pos"]
    st["quat_build"][...] = st["quat"]
    st["n_builds"] += 1


def _start_apart(st):
    """What :func:`msm.dem.engine.initial_forces` gives when nothing touches, without it.

    Returns False, changing nothing, when a sphere reaches a plane (as an infinite plane, as
    the kernel sees it), a body with a true-shape correction comes within its reach of one,
    or a listed pair overlaps.  Otherwise fills the same arrays with the same arithmetic
    (``vpred``, ``wpred``, ``sph_d``, ``sph_x``; zero ``force`` and ``torque``; the corrected
    bodies' plane histories cleared) and returns True.  A run that starts apart, the usual
    start, then never calls that kernel: its compile (about 13 CPU-s, a second copy of the
    contact code) is paid only by runs that start in contact.
    """
    Rm, pos, sb, off = st["Rm"], st["pos"], st["sph_body"], st["sph_off"]
    R = Rm[sb]
    sph_d = R[:, :, 0] * off[:, 0:1] + R[:, :, 1] * off[:, 1:2] + R[:, :, 2] * off[:, 2:3]
    sph_x = pos[sb] + sph_d
    rad = st["sph_rad"]
    pt, nrm = st["pl_point"], st["pl_normal"]
    corrected = st["curv_idx"] >= 0
    if len(pt):
        gap = (sph_x[:, None, :] - pt[None, :, :]) * nrm[None, :, :]
        if np.any(gap.sum(axis=2) < rad[:, None] * (1 + 1e-9)):
            return False
        if corrected.any():
            gb = ((pos[corrected][:, None, :] - pt[None, :, :]) * nrm[None, :, :]).sum(axis=2)
            if np.any(gb <= st["reach"][corrected][:, None] * (1 + 1e-9)):
                return False
    pairs = st["pairs"]
    if len(pairs):
        i, j = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
        if np.any(np.linalg.norm(sph_x[i] - sph_x[j], axis=1) < (rad[i] + rad[j]) * (1 + 1e-9)):
            return False
    wb = st["Lb"] * st["inv_inertia"]
    st["vpred"][:] = st["vel"]
    st["wpred"][:] = Rm[:, :, 0] * wb[:, 0:1] + Rm[:, :, 1] * wb[:, 1:2] + Rm[:, :, 2] * wb[:, 2:3]
    st["sph_d"][:] = sph_d
    st["sph_x"][:] = sph_x
    st["force"][:] = 0.0
    st["torque"][:] = 0.0
    if corrected.any() and len(pt):  # as the merged plane contact does when apart
        st["curv_state"][corrected] = 0.0
        st["shear_pl"][st["sph_first"][:-1][corrected]] = 0.0
    return True


def start(st):
    """Forces of the current state (before the first step) and the potential-energy reference."""
    rotations(st["quat"], st["Rm"])
    st["pe_ref"][...] = st["pos"]
    if not _start_apart(st):
        initial_forces(st)


def initial_forces(st):
    """:func:`msm.dem.engine.initial_forces` on the state ``st`` (its rotations current)."""
    from . import engine as E

    check_packed(st)
    a = kernel_args(st, ("pos", "vel", "Lb", "mass", "inertia", "inv_mass", "inv_inertia", "body_mat",
                         "force", "torque", "Rm", "vpred", "wpred"))
    E.initial_forces(st["law"], *a, st["sph_first"], st["sph_body"], st["sph_off"], st["sph_rad"],
                     st["sph_x"], st["sph_d"], st["params"], st["pl_point"], st["pl_normal"], st["pl_mat"],
                     st["shear_pl"], st["pairs"], st["pcount"], st["jcount"], st["jlist"], st["curv_idx"],
                     st["curv"], st["curv_k"], st["curv_state"])


def rec_buffers(n, B, S):
    """Recording buffers for ``n`` frames of ``B`` bodies (``S`` > 0: with the sphere contacts)."""
    return {"time": np.zeros(n), "pos": np.zeros((n, B, 3)), "quat": np.zeros((n, B, 4)),
            "vel": np.zeros((n, B, 3)), "w": np.zeros((n, B, 3)), "fn": np.zeros((n, B)),
            "ft": np.zeros((n, B)), "def": np.zeros((n, B)), "ke": np.zeros((n, B)),
            "el": np.zeros((n, B)), "pe": np.zeros((n, B)), "diss": np.zeros((n, B)), "work": np.zeros((n, B)),
            "sf": np.zeros((n if S else 1, max(S, 1), 3)), "sp": np.zeros((n if S else 1, max(S, 1), 3))}


def advance(st, n, step0, stride, t0, dt, gravity, *, max_overlap_fraction, gap_steps,
            record_contacts=False, skip_far=True, threads=1, stride_free=None, t_origin=None):
    """Run ``n`` steps from global step ``step0`` (time ``t0``); returns (status, steps done,
    recorded frames: a dict of ``REC_KEYS`` arrays, trimmed).  ``threads`` > 1: the prange
    kernel (results are the same).  ``stride_free`` (a multiple of ``stride``): adaptive
    recording, frames at ``stride`` only while a body's contact is in motion, else at
    ``stride_free`` (:func:`msm.dem.engine._end_step`); None: every ``stride``.  The sleeping
    bodies follow :func:`sleep_state`.  With moving surfaces at most
    ``surface_motion.MOTION_CHUNK_STEPS`` steps are run (the motion is sampled at their
    times); the caller loops on the steps done.  ``t_origin`` (s): the time of global step 0
    of the caller's run (``t0`` = ``t_origin + step0 dt`` up to rounding); given, the surfaces
    are sampled at ``t_origin + k dt`` for global steps ``k`` and the samples are kept for the
    chunks that follow (a chunk cut short by a list rebuild does not sample them again)."""
    from . import engine as E

    B = st["pos"].shape[0]
    S = st["sph_x"].shape[0]
    if st["has_motion"]:
        from .surface_motion import MOTION_CHUNK_STEPS, plane_table

        n = min(n, MOTION_CHUNK_STEPS)
        if t_origin is None:
            times = t0 + dt * np.arange(1, n + 1)
            st["pl_tab"] = np.ascontiguousarray(plane_table(st["pl_specs"], times).reshape(len(st["pl_specs"]),
                                                                                              n, 12))
        else:
            times, st["pl_tab"] = _motion_samples(st, n, step0, dt, t_origin)
            n = len(times)
    skin = st.get("list_skin", st["skin"])  # the skin the lists were built with
    if st.get("msh_moving"):
        # the lists stay valid while a sphere moves less than skin / 2 relative to the mesh: the
        # bodies get what the mesh's own drift since the build leaves (a shorter chunk, or a
        # rebuild first, when the mesh drifts more than skin / 4)
        tab = mesh_table(st["msh_spec"], times)
        drift = _mesh_drift(st, tab)
        if drift > 0.25 * skin:
            rebuild(st)
            drift = _mesh_drift(st, tab)
            while drift > 0.25 * skin and n > 1:
                n = max(1, n // 2)
                tab, times = tab[:n], times[:n]
                drift = _mesh_drift(st, tab)
            st["pl_tab"] = np.ascontiguousarray(st["pl_tab"][:, :n])
        st["msh_tab"] = tab
        skin = skin - 2.0 * drift
    n_rec = (step0 + n) // stride - step0 // stride
    rec = rec_buffers(n_rec, B, S if record_contacts else 0)
    if threads == 1:  # the ahead-of-time build when installed (msm.dem.aot), else numba's
        from .aot import BuiltKernel, serial_kernel

        kernel = serial_kernel()
    else:
        kernel = E.steps_parallel
    if threads == 1 and isinstance(kernel, BuiltKernel):
        n_chunks = 8  # unused serially; the built kernel needs no numba (a warm drop imports none)
    else:
        import numba

        # get_num_threads starts numba's threads: a kernel loaded from numba's cache that calls
        # get_thread_id crashes when they are not started
        n_chunks = 8 * numba.get_num_threads()
    coarse = stride if stride_free is None else int(stride_free)
    if coarse % stride:
        raise ValueError(f"stride_free ({coarse}) must be a multiple of stride ({stride})")
    st["rec_ctl"][0] = coarse
    st["rec_ctl"][1] = coarse - step0 % coarse
    check_packed(st)
    status, steps, got = kernel(
        n, step0, stride, t0, dt, st["law"], gravity, skin, max_overlap_fraction, gap_steps,
        n_chunks, bool(skip_far), st["ref_normal"], *kernel_args(st, STATE_KEYS),
        *[rec[k] for k in REC_KEYS], record_contacts,
        (st["has_motion"], st["pl_tab"], st["pl_vel"], st["work_total"], rec["work"], st["msh_vel"],
         st["feat_surf"], st["msh_moving"], st["msh_tab"], st["msh_pose"], st["msh_c"], st["sph_xm"]),
        (st["sleep_on"], st["asleep"], st["sl_wake"], st["quiet"], st["sleep_v2"], st["sleep_n"], st["busy"],
         st["rec_v2"], st["rec_ctl"], st["lazy"]), st["blk"])
    if got < n_rec:
        rec = {k: (v[:got] if (k not in ("sf", "sp") or record_contacts) else v) for k, v in rec.items()}
    from .events import drain

    drain(st)  # the finished contact events of this chunk into Python (bounded kernel buffers)
    if status == E.EVENT_FULL:  # drained: the status of the step without it
        st["ev_flushes"] = st.get("ev_flushes", 0) + 1
        bstat = st["bstat"]
        bad = [int(x) for x in bstat if x not in (E.OK, E.REBUILD, E.EVENT_FULL)]
        status = bad[0] if bad else (E.REBUILD if (bstat == E.REBUILD).any() else E.OK)
    return status, steps, rec


def first_frame(st, time, gravity, record_contacts):
    """The recorded frame of the current state (frame 0 of a run), as lists of arrays."""
    from . import engine as E

    B = st["pos"].shape[0]
    rotations(st["quat"], st["Rm"])
    w = np.einsum("bij,bj->bi", st["Rm"], st["Lb"] / st["inertia"])
    ke = np.array([E.kinetic_energy.py_func(b, st["vel"], st["Lb"], st["mass"], st["inertia"]) for b in range(B)])
    pe = -st["mass"] * np.sum((st["pos"] - st["pe_ref"]) * gravity, axis=1)  # no BLAS call
    fr = {"time": [np.array([time])], "pos": [st["pos"].copy()[None]], "quat": [st["quat"].copy()[None]],
          "vel": [st["vel"].copy()[None]], "w": [w[None]], "fn": [st["bout"][None, :, E.O_FN].copy()],
          "ft": [np.linalg.norm(st["bout"][None, :, E.O_FTX:E.O_FTZ + 1], axis=2)],
          "def": [st["bout"][None, :, E.O_D].copy()], "ke": [ke[None]],
          "el": [st["bout"][None, :, E.O_EL].copy()], "pe": [pe[None]], "diss": [st["diss_total"][None].copy()],
          "work": [st["work_total"][None].copy()],
          "sf": [], "sp": []}
    if record_contacts:
        on = st["active"][st["sph_body"]][:, None] != 0
        fr["sf"].append(np.where(on, st["sph_force"], 0.0)[None])
        fr["sp"].append(st["sph_point"].copy()[None])
    return fr


def numba_pool_size():
    """``numba.config.NUMBA_NUM_THREADS`` (numba's thread pool size: a kernel's thread ids are
    below it) without importing numba when it is not imported: numba's own rule, the
    ``NUMBA_NUM_THREADS`` environment variable, else the CPUs this process may run on."""
    import os
    import sys

    if "numba" in sys.modules:
        import numba

        return numba.config.NUMBA_NUM_THREADS
    try:
        default = max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        default = max(1, os.cpu_count() or 1)
    value = os.environ.get("NUMBA_NUM_THREADS")
    if value is None:
        return default
    try:
        return int(value)
    except ValueError:  # numba warns and takes the default
        return default


def _mesh_scratch(cap):
    """Per-thread scratch rows of the mesh contacts of one sphere (``cap`` >= its candidates)."""
    from .engine import MAX_MESH_CONTACTS, N_HIST

    T = numba_pool_size()
    return (np.empty((T, cap, 8)), np.empty((T, cap), np.int32), np.empty((T, cap, 2), np.int64),
            np.empty((T, cap)), np.empty((T, cap, 3)), np.empty((T, cap, 3)),
            np.empty((T, MAX_MESH_CONTACTS, N_HIST)))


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
