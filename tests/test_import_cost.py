"""`import msm` and `msm --help` compile nothing and import neither rerun nor cv2 (nor numba)."""
import subprocess
import sys


def _modules_after(code):
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sys.modules))"],
                         capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_import_msm_is_light():
    mods = _modules_after("import msm")
    assert not {"rerun", "cv2", "numba", "trimesh", "matplotlib", "dask"} & mods


def test_msm_help_is_light():
    code = ("import sys\nfrom msm.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass")
    mods = _modules_after(code)
    assert not {"rerun", "cv2", "numba", "trimesh", "matplotlib", "dask"} & mods


def test_public_modules_are_reachable_after_import_msm():
    """The README's modules work after a plain `import msm`, and naming them stays light."""
    code = ("import msm\n"
            "assert callable(msm.demo.run_demo) and callable(msm.studies.damping)\n"
            "assert callable(msm.sweep.run_sweep) and callable(msm.export.export)\n"
            "assert {'demo', 'studies', 'sweep', 'export'} <= set(dir(msm))")
    mods = _modules_after(code)
    assert not {"rerun", "cv2", "numba", "trimesh", "matplotlib", "dask"} & mods


HEAVY = {"rerun", "cv2", "trimesh", "matplotlib", "dask", "skimage", "pyarrow", "networkx"}


def test_msm_drop_of_a_sphere_imports_no_heavy_module():
    """`msm drop --sphere` needs numpy (and numba without the built kernels) only: no mesh, plotting,
    recording or image library."""
    code = ("import sys, contextlib, io\nfrom msm.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n        main(['drop', '--sphere', '0.07', '--height', '0.02'])\n"
            "    except SystemExit:\n        pass")
    mods = _modules_after(code)
    assert "msm.dem.engine" in mods  # it did run the drop
    assert not (HEAVY | {"scipy.spatial", "scipy.optimize"}) & mods, sorted((HEAVY | {"scipy.spatial"}) & mods)
    # nor msm.studies (the accuracy map's parse), and with the built kernels (no numba imported)
    # neither numpy.ma (np.unique's check imports it) nor tempfile, which numba itself imports
    light = {"msm.studies"} if "numba" in mods else {"numpy.ma", "msm.studies", "tempfile"}
    assert not light & mods, sorted(light & mods)


def test_fit_imports_no_plotting_recording_or_image_library():
    code = ("import warnings\nwarnings.simplefilter('ignore')\nimport trimesh, msm\n"
            "from msm.shape import Shape\n"
            "ball = Shape.from_trimesh(trimesh.creation.icosphere(subdivisions=2, radius=0.03), units='m')\n"
            "msm.fit(ball, n=2, target_voxels=2000)")
    mods = _modules_after(code)
    assert "msm.fitting._kernels" in mods
    assert not {"rerun", "cv2", "matplotlib", "dask", "skimage", "pyarrow"} & mods


def test_msm_drop_builds_only_its_own_command():
    """A run of one sub-command imports that sub-command's module only (building every
    sub-command's parser cost more than the parse); ``msm --help`` still lists them all."""
    code = ("import sys, contextlib, io\nfrom msm.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n        main(['drop', '--sphere', '0.07', '--height', '0.02'])\n"
            "    except SystemExit:\n        pass")
    mods = _modules_after(code)
    assert "msm.cli.drop" in mods
    others = {f"msm.cli.{c}" for c in ("demo", "fit", "capture", "replay", "study", "sweep", "calibrate", "scene")}
    assert not others & mods, sorted(others & mods)
    out = subprocess.run([sys.executable, "-m", "msm", "--help"], capture_output=True, text=True, check=True).stdout
    from msm.cli import COMMANDS

    assert all(c in out for c in COMMANDS), out


def test_cli_process_skips_the_shutdown_collection():
    """The command line freezes the garbage collector at exit (the shutdown's collections over
    numba's objects cost about a third of a warm `msm drop`); atexit handlers registered before
    it still run after it."""
    code = ("import atexit, gc, contextlib, io\n"
            "atexit.register(lambda: print('FROZEN', gc.get_freeze_count() > 0))\n"
            "from msm.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    main(['drop', '--sphere', '0.07', '--height', '0.02'])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "FROZEN True" in out, out


def test_unique_is_numpys():
    """msm.dem.drop.unique (np.unique without the numpy.ma check that imports numpy.ma on a warm
    drop) gives np.unique's values, NaN and duplicates included."""
    import numpy as np

    from msm.dem.drop import unique

    rng = np.random.default_rng(3)
    cases = [np.array([]), np.array([0.035]), np.array([3.0, 1.0, 3.0, 2.0]), rng.integers(0, 5, 40).astype(float),
             np.array([np.nan, 1.0, np.nan, 0.5]), np.array([np.nan]), rng.random((4, 5)), rng.integers(0, 9, 30)]
    for a in cases:
        got, want = unique(a), np.unique(a)
        assert got.dtype == want.dtype and np.array_equal(got, want, equal_nan=True), a


def test_mesh_grid_median_is_numpys():
    """msm.dem.meshsurface._median (np.median without its NaN check, which imports numpy.ma) gives
    np.median's bits on odd and even sizes."""
    import numpy as np

    from msm.dem.meshsurface import _median

    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 4, 7, 10, 101, 1000):
        a = rng.random(n) * 0.01
        got, want = _median(a), np.median(a)
        assert type(got) is type(want) and got.tobytes() == want.tobytes(), n
    assert np.isnan(_median(np.array([1.0, np.nan, 2.0])))
