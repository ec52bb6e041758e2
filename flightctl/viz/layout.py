"""The rerun layout: entity paths, static scene, per-cycle logging, the blueprint.

One layout for `sim`, `serve`, `sitl` and `replay`. Everything here runs on the logging
thread (`flightctl.viz.logger`), never on the control loop.

Entity layout (timeline ``time``: flight time in seconds)::

    world                      ViewCoordinates RIGHT_HAND_Z_UP (static; world ENU, z up)
    world/reference            LineStrips3D of the whole reference, or the goal (static)
    world/reference/now        Points3D, reference position at t
    world/aperture/gap         Boxes3D wireframe: the free gap |z - h_z| <= a_z (static)
    world/aperture/walls       Boxes3D translucent: the footprint 0.3 m above/below the gap
    world/envelope/floor       Boxes3D solid: the floor plane z = floor_z_m (static)
    world/envelope/keep_out    Boxes3D translucent: keep-out boxes (static)
    world/envelope/geofence    Boxes3D wireframe: the geofence, if any (static)
    world/drone                Transform3D, actual position and attitude
    world/drone/axes           Arrows3D body x, y, z (static, moves with world/drone)
    world/drone/arms           LineStrips3D the X frame (static)
    world/path                 LineStrips3D actual path (last `path_points` samples)
    world/prediction           LineStrips3D + Points3D, predicted positions of this cycle
    world/tube                 Ellipsoids3D position tube ellipsoids along the prediction
    plots/rotor{i}             Scalars: command, u_min, u_max, then u_max - rho[j] and
                               u_min + rho[j] for each j in `tight_stages` (model units)
    plots/tube_radius          Scalars: rho per rotor, max over the horizon
    plots/tube_radius/max      Scalars: max rho (replay of a service log without rho_u)
    plots/position_error       Scalars: x, y, z, |e| (m) against the reference at t
    plots/tilt_deg             Scalars: tilt of the state, and the envelope's limit
    plots/speed_m_s            Scalars: |v_xy|, |v_z| and their limits
    plots/qp_iterations        Scalars
    plots/cycle_ms             Scalars: feedback, preparation, gains, tubes[, cycle work]
    plots/dropped_frames       Scalars: frames the loop dropped so far (queue full)
    plots/estimate/{gx,gy,gz,mp}  with an estimator: p_hat, its band p_hat -+ sqrt(W_ii)
                               (the tubes' W), and the plant's p when known (m, kg)
    plots/param_halfwidth      sqrt(W_ii) / Delta p_max: the tubes' W against the prior box
    status                     TextLog: QP status / service mode when it changes

Series names and colours (SeriesLines) are logged once, static.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

TIGHT_STAGES = (1, 2, 3)
"""Stages whose tightened bounds are plotted (rho_0 = 0, so stage 0 is the nominal bound)."""

ROTOR_COLOURS = ((31, 119, 180), (44, 160, 44), (214, 39, 40), (148, 103, 189))
GREY = (140, 140, 140)
TIGHT_COLOURS = ((255, 127, 14), (255, 170, 60), (255, 210, 120))
ARM_M = 0.12
AXIS_M = 0.2
WALL_M = 0.3

WORLD = "world"
ENTITIES_3D = ("world/reference", "world/reference/now", "world/drone", "world/drone/axes",
               "world/drone/arms", "world/path", "world/prediction", "world/tube")
ENTITIES_APERTURE = ("world/aperture/gap", "world/aperture/walls")
ENTITIES_ENVELOPE = ("world/envelope/floor", "world/envelope/keep_out",
                     "world/envelope/geofence")
ENTITIES_PLOTS = tuple(f"plots/rotor{i}" for i in range(4)) + (
    "plots/tube_radius", "plots/position_error", "plots/qp_iterations", "plots/cycle_ms",
    "plots/dropped_frames", "plots/tilt_deg", "plots/speed_m_s")
PARAM_NAMES = ("gx", "gy", "gz", "mp")
ENTITIES_ESTIMATION = tuple(f"plots/estimate/{n}" for n in PARAM_NAMES) + (
    "plots/param_halfwidth",)
FLOOR_HALF_M = 6.0   # the floor plane is drawn this far around the start
CYCLE_MS_SERIES = ("feedback", "preparation", "gains", "tubes", "cycle work")


def rotor_series_names(tight_stages=TIGHT_STAGES) -> list[str]:
    names = ["command", "u_min", "u_max"]
    for j in tight_stages:
        names += [f"u_max - rho[{j}]", f"u_min + rho[{j}]"]
    return names


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) to unit quaternions (..., 4), xyzw (Shepperd)."""
    R = np.asarray(R, dtype=float)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    q = np.empty((len(R), 4))
    tr = np.trace(R, axis1=1, axis2=2)
    for n, (m, t) in enumerate(zip(R, tr, strict=True)):
        if t > 0:
            s = 2.0 * np.sqrt(1.0 + t)
            q[n] = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s,
                    (m[1, 0] - m[0, 1]) / s, 0.25 * s)
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            q[n] = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s,
                    (m[2, 1] - m[1, 2]) / s)
        elif m[1, 1] > m[2, 2]:
            s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
            q[n] = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s,
                    (m[0, 2] - m[2, 0]) / s)
        else:
            s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
            q[n] = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s,
                    (m[1, 0] - m[0, 1]) / s)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(*shape, 4)


def tube_ellipsoids(position_tube: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-axes (M, 3) and orientations (M, 4, xyzw) of the ellipsoids {r: r' P^-1 r <= 1}
    for P = Pi_r W Pi_r' (M, 3, 3): half-axes sqrt(eigenvalues), axes the eigenvectors
    (made right-handed)."""
    P = np.asarray(position_tube, dtype=float)
    P = 0.5 * (P + np.swapaxes(P, -1, -2))
    w, V = np.linalg.eigh(P)
    V = V.copy()
    flip = np.linalg.det(V) < 0
    V[flip, :, 2] *= -1.0
    return np.sqrt(np.maximum(w, 0.0)), matrix_to_quat_xyzw(V)


def blueprint(scenario=None) -> rrb.Blueprint:
    """3-D world left, rotor inputs right, the other series below. With a scenario, the
    eye looks at the middle of the flight area from behind-left and above."""
    rotor_views = [rrb.TimeSeriesView(origin=f"plots/rotor{i}", name=f"rotor {i} input",
                                      plot_legend=rrb.PlotLegend(visible=i == 0))
                   for i in range(4)]
    eye = None
    if scenario is not None:
        pts = [np.asarray(scenario.start, dtype=float)]
        if scenario.goal is not None:
            pts.append(np.asarray(scenario.goal, dtype=float))
        if scenario.waypoints is not None:
            pts += list(np.asarray(scenario.waypoints, dtype=float))
        pts = np.array(pts)
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        span = max(float(np.max(pts.max(axis=0) - pts.min(axis=0))), 1.0)
        eye = rrb.EyeControls3D(position=centre + span * np.array([-0.35, -1.1, 0.55]),
                                look_target=centre, eye_up=[0.0, 0.0, 1.0])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin=WORLD, name="world (ENU, z up)", eye_controls=eye),
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin="plots/position_error", name="position error m"),
                    rrb.TimeSeriesView(origin="plots/tube_radius", name="tube radius rho"),
                    rrb.TimeSeriesView(origin="plots/param_halfwidth",
                                       name="W half-widths / prior"),
                ),
                rrb.Grid(*[rrb.TimeSeriesView(origin=f"plots/estimate/{n}",
                                              name=f"estimate {n}",
                                              plot_legend=rrb.PlotLegend(visible=i == 0))
                           for i, n in enumerate(PARAM_NAMES)], grid_columns=4),
                row_shares=[3, 1, 1],
            ),
            rrb.Vertical(
                rrb.Grid(*rotor_views, grid_columns=2),
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin="plots/qp_iterations", name="QP iterations"),
                    rrb.TimeSeriesView(origin="plots/cycle_ms", name="cycle ms"),
                    rrb.TimeSeriesView(origin="plots/dropped_frames", name="dropped frames"),
                ),
                row_shares=[3, 1],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def log_static(rec: rr.RecordingStream, scenario, tight_stages=TIGHT_STAGES) -> None:
    """The scene and the series styles, once."""
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if scenario is not None:
        if scenario.kind == "aperture" or scenario.waypoints is None:
            goal = scenario.reference(np.array([0.0]))[0]
            rec.log("world/reference", rr.Points3D(goal, radii=0.03, colors=[GREY],
                                                   labels=["goal"]), static=True)
        else:
            t = np.linspace(0.0, scenario.duration_s, 400)
            rec.log("world/reference", rr.LineStrips3D([scenario.reference(t)[0]],
                                                       colors=[GREY], radii=0.005),
                    static=True)
        ap = scenario.aperture
        if ap is not None:
            x0, x1 = ap.x_range
            y0, y1 = ap.y_range
            lo, hi = ap.center_z - ap.half_height, ap.center_z + ap.half_height
            c = [(x0 + x1) / 2, (y0 + y1) / 2]
            rec.log("world/aperture/gap", rr.Boxes3D(
                centers=[[*c, ap.center_z]], half_sizes=[[(x1 - x0) / 2, (y1 - y0) / 2,
                                                          ap.half_height]],
                colors=[(0, 200, 0)], labels=["gap"], fill_mode="majorwireframe"),
                static=True)
            wall = WALL_M            # drawn this far above and below the gap
            rec.log("world/aperture/walls", rr.Boxes3D(
                mins=[[x0, y0, lo - wall], [x0, y0, hi]],
                sizes=[[x1 - x0, y1 - y0, wall], [x1 - x0, y1 - y0, wall]],
                colors=[(120, 120, 120, 90)], fill_mode="solid"), static=True)
        _log_envelope(rec, scenario)
    # the drone's body, moved by the Transform3D at world/drone
    rec.log("world/drone/axes", rr.Arrows3D(
        vectors=np.eye(3) * AXIS_M, colors=[(255, 0, 0), (0, 255, 0), (0, 0, 255)]),
        static=True)
    d = ARM_M / np.sqrt(2)
    rec.log("world/drone/arms", rr.LineStrips3D(
        [[[d, d, 0], [-d, -d, 0]], [[d, -d, 0], [-d, d, 0]]], colors=[(230, 230, 230)],
        radii=0.008), static=True)
    # styles only: a static component shadows the temporal values of the same component
    rec.log("world/path", rr.LineStrips3D.from_fields(colors=[(31, 119, 180)], radii=0.006),
            static=True)
    rec.log("world/reference/now", rr.Points3D.from_fields(colors=[GREY], radii=0.02),
            static=True)
    # series styles
    names = rotor_series_names(tight_stages)
    for i in range(4):
        colours = [ROTOR_COLOURS[i], GREY, GREY]
        for n in range(len(tight_stages)):
            colours += [TIGHT_COLOURS[n % len(TIGHT_COLOURS)]] * 2
        rec.log(f"plots/rotor{i}", rr.SeriesLines(names=names, colors=colours,
                                                  widths=[2.0] + [1.0] * (len(names) - 1)),
                static=True)
    rec.log("plots/tube_radius", rr.SeriesLines(names=[f"rotor {i}" for i in range(4)],
                                                colors=ROTOR_COLOURS), static=True)
    rec.log("plots/position_error", rr.SeriesLines(
        names=["x", "y", "z", "|e|"], colors=[(255, 0, 0), (0, 170, 0), (0, 0, 255),
                                              (0, 0, 0)]), static=True)
    rec.log("plots/qp_iterations", rr.SeriesLines(names=["QP iterations"],
                                                  colors=[(100, 100, 100)]), static=True)
    rec.log("plots/cycle_ms", rr.SeriesLines(
        names=list(CYCLE_MS_SERIES), colors=[(31, 119, 180), (255, 127, 14), (44, 160, 44),
                                             (214, 39, 40), (0, 0, 0)]), static=True)
    for n in PARAM_NAMES:
        unit = "kg" if n == "mp" else "m"
        rec.log(f"plots/estimate/{n}", rr.SeriesLines(
            names=[f"p_hat {n} {unit}", "- sqrt(W_ii)", "+ sqrt(W_ii)", "true"],
            colors=[(31, 119, 180), (160, 190, 230), (160, 190, 230), (0, 0, 0)]),
            static=True)
    rec.log("plots/param_halfwidth", rr.SeriesLines(names=list(PARAM_NAMES)), static=True)
    rec.log("plots/dropped_frames", rr.SeriesLines(names=["dropped"], colors=[(214, 39, 40)]),
            static=True)


def _log_envelope(rec: rr.RecordingStream, scenario) -> None:
    """The envelope's static geometry and the styles of its plots."""
    env = scenario.envelope
    x0, y0 = float(scenario.start[0]), float(scenario.start[1])
    rec.log("world/envelope/floor", rr.Boxes3D(
        centers=[[x0, y0, env.floor_z_m - 0.005]], half_sizes=[[FLOOR_HALF_M, FLOOR_HALF_M,
                                                                0.005]],
        colors=[(110, 90, 60, 120)], fill_mode="solid", labels=["floor"]), static=True)
    if env.keep_out:
        rec.log("world/envelope/keep_out", rr.Boxes3D(
            mins=[b.lower for b in env.keep_out],
            sizes=[np.subtract(b.upper, b.lower) for b in env.keep_out],
            colors=[(214, 39, 40, 110)], fill_mode="solid"), static=True)
    if env.geofence is not None:
        g = env.geofence
        rec.log("world/envelope/geofence", rr.Boxes3D(
            mins=[g.lower], sizes=[np.subtract(g.upper, g.lower)], colors=[(0, 120, 255)],
            fill_mode="majorwireframe", labels=["geofence"]), static=True)
    rec.log("plots/tilt_deg", rr.SeriesLines(names=["tilt", "limit"],
                                             colors=[(31, 119, 180), GREY]), static=True)
    rec.log("plots/speed_m_s", rr.SeriesLines(
        names=["|v_xy|", "|v_z|", "limit xy", "limit z"],
        colors=[(31, 119, 180), (44, 160, 44), (120, 150, 200), (130, 190, 130)]),
        static=True)


class FrameWriter:
    """Converts frames (`flightctl.viz.logger.Frame`) into rerun calls; keeps the path."""

    def __init__(self, rec: rr.RecordingStream, scenario, *, tight_stages=TIGHT_STAGES,
                 path_points: int = 2000):
        self.rec = rec
        self.scenario = scenario
        self.tight_stages = tuple(tight_stages)
        self.path_points = path_points
        self._path: list[np.ndarray] = []
        self._last_status: str | None = None
        self._max_styled = False
        if scenario is not None:
            v = scenario.vehicle
            self.u_min = np.asarray(v.input_min, dtype=float) * np.ones(4)
            self.u_max = np.asarray(v.input_max, dtype=float) * np.ones(4)
            self.input_scale = float(v.input_scale_rad2_s2)
            self.prior_halfwidth = np.asarray(scenario.controller.param_deviation_max,
                                              dtype=float)
        else:
            self.prior_halfwidth = None
            self.u_min = self.u_max = None
            self.input_scale = None

    def write(self, f, dropped: int = 0) -> None:
        rec = self.rec
        rec.set_time("time", duration=float(f.t_s))
        r = None
        if f.x is not None:
            r = f.x[0:3]
            rec.log("world/drone", rr.Transform3D(translation=r,
                                                  quaternion=wxyz_to_xyzw(f.x[6:10])))
        elif f.position is not None:
            r = f.position
            rec.log("world/drone", rr.Transform3D(translation=r))
        if r is not None:
            self._path.append(np.asarray(r, dtype=float))
            if len(self._path) > self.path_points:
                del self._path[: len(self._path) - self.path_points]
            if len(self._path) >= 2:
                rec.log("world/path", rr.LineStrips3D([np.array(self._path)]))
        if self.scenario is not None and f.x is not None:
            env, v = self.scenario.envelope, f.x[3:6]
            cos_tilt = 1.0 - 2.0 * (f.x[7] ** 2 + f.x[8] ** 2)
            rec.log("plots/tilt_deg", rr.Scalars(
                [float(np.degrees(np.arccos(np.clip(cos_tilt, -1.0, 1.0)))), env.max_tilt_deg]))
            rec.log("plots/speed_m_s", rr.Scalars(
                [float(np.hypot(v[0], v[1])), abs(float(v[2])), env.max_speed_horizontal_m_s,
                 env.max_speed_vertical_m_s]))
        if self.scenario is not None:
            ref = self.scenario.reference(np.array([f.t_s]))[0][0]
            rec.log("world/reference/now", rr.Points3D([ref]))
            if r is not None:
                e = np.asarray(r) - ref
                rec.log("plots/position_error",
                        rr.Scalars([e[0], e[1], e[2], float(np.linalg.norm(e))]))
        if f.x_pred is not None:
            rp = f.x_pred[:, 0:3]
            rec.log("world/prediction", rr.LineStrips3D([rp], colors=[(255, 127, 14)],
                                                        radii=0.004),
                    rr.Points3D(rp, colors=[(255, 127, 14)], radii=0.008))
        if f.position_tube is not None and f.x_pred is not None:
            half, quat = tube_ellipsoids(f.position_tube)
            rec.log("world/tube", rr.Ellipsoids3D(
                centers=f.x_pred[:, 0:3], half_sizes=half, quaternions=quat,
                colors=[(255, 127, 14, 60)], fill_mode="majorwireframe"))
        u = f.u
        if u is None and f.command_rad_s is not None and self.input_scale:
            u = np.square(np.asarray(f.command_rad_s, dtype=float)) / self.input_scale
        if u is not None and self.u_min is not None:
            for i in range(4):
                vals = [u[i], self.u_min[i], self.u_max[i]]
                for j in self.tight_stages:
                    rho = 0.0
                    if f.rho_u is not None and j < len(f.rho_u):
                        rho = f.rho_u[j, i]
                    vals += [self.u_max[i] - rho, self.u_min[i] + rho]
                rec.log(f"plots/rotor{i}", rr.Scalars(vals))
        if f.rho_u is not None:
            rec.log("plots/tube_radius", rr.Scalars(np.max(f.rho_u, axis=0)))
        elif f.rho_u_max is not None:       # a service log: only the largest radius
            if not self._max_styled:
                self._max_styled = True
                rec.log("plots/tube_radius/max", rr.SeriesLines(
                    names=["max over rotors and stages"], colors=[(0, 0, 0)]), static=True)
            rec.log("plots/tube_radius/max", rr.Scalars([f.rho_u_max]))
        if f.qp_iterations is not None:
            rec.log("plots/qp_iterations", rr.Scalars([f.qp_iterations]))
        if f.times is not None:
            vals = list(f.times)
            if f.cycle_ms is not None:
                vals.append(f.cycle_ms)
            rec.log("plots/cycle_ms", rr.Scalars(vals))
        rec.log("plots/dropped_frames", rr.Scalars([dropped]))
        if f.p_hat is not None:
            half = f.param_halfwidth
            for i, n in enumerate(PARAM_NAMES):
                vals = [f.p_hat[i], f.p_hat[i] - half[i], f.p_hat[i] + half[i]]
                if f.p_true is not None:
                    vals.append(f.p_true[i])
                rec.log(f"plots/estimate/{n}", rr.Scalars(vals))
            if self.prior_halfwidth is not None:
                rec.log("plots/param_halfwidth", rr.Scalars(half / self.prior_halfwidth))
        status = f.status if f.mode is None else f"{f.mode} / {f.status}"
        if status != self._last_status:
            self._last_status = status
            rec.log("status", rr.TextLog(f"t = {f.t_s:.3f} s: {status}"))
