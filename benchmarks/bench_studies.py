"""Multi-sphere artefact by N and orientation, uncorrected and corrected (issue 6).

Prolate spheroid 45 x 30 x 30 mm (apple material, 801 kg/m^3) fitted with N spheres
(axial and optimize), hitting a rigid plane at 2 m/s, elastic Hertz, no gravity, no friction,
flat (0 deg) to end-on (90 deg).  Reference: Hertz with the spheroid's principal radii at the
contact (Johnson 1985, section 4.2, exact elliptic integrals) and the rigid body's effective
mass at the contact point.  Prints the relative peak-force error of each.

Run: python benchmarks/bench_studies.py
"""
import numpy as np

import msm
from msm.dem.contact import hertz_peak
from msm.dem.curvature import ContactCurvature, equivalent_radius, principal_radii
from msm.fitting import shapes

A, B = 0.0225, 0.015
D2 = np.array([A, B, B]) ** 2


def main():
    mesh = shapes.spheroid(A, B, B)
    cc = ContactCurvature.from_ellipsoid(A, B, B)
    pr = msm.materials.pair(msm.materials.get("apple"), "rigid")
    oris = {"flat": [0, 0, 0], "tilt30": [0, 30, 0], "tilt60": [0, 60, 0], "end": [0, 90, 0]}
    print(f"{'N':>3} {'method':8s} " + " ".join(f"{k + ' raw':>11s} {k + ' corr':>11s}" for k in oris))
    worst = {False: 0.0, True: 0.0}
    for n in (5, 8, 13, 20):
        for meth in ("axial", "optimize"):
            body = msm.fit(mesh, n=n, method=meth, density=801.0)[0]
            cells = []
            for ori in oris.values():
                R0 = msm.quaternion.to_matrix(msm.quaternion.as_quaternion(ori))
                nb = R0.T @ np.array([0.0, 0.0, 1.0])
                R1, R2, p = principal_radii(lambda x: np.sqrt((x * x) @ D2), -nb[None], 0.005)
                un = np.cross(p[0], nb)
                meff = 1 / (1 / body.mass + np.sum(un ** 2 / body.inertia_principal))
                ref = hertz_peak(meff, 2.0, pr.effective_modulus, equivalent_radius(R1[0], R2[0]))[0]
                for corr in (False, True):
                    r = msm.drop(body, 0.0, surface="rigid", material="apple", contact="hertz", orientation=ori,
                                 velocity=2.0, gravity=0.0, friction=0.0, duration=0.004,
                                 curvature=cc if corr else None)
                    err = r.first.peak_normal_force / ref - 1
                    worst[corr] = max(worst[corr], abs(err))
                    cells.append(f"{100 * err:+10.1f}%")
            print(f"{body.n:3d} {meth:8s} " + " ".join(cells))
    print(f"worst |error|: uncorrected {100 * worst[False]:.1f}%, corrected {100 * worst[True]:.1f}%")


if __name__ == "__main__":
    main()
