/* The decision of rlorca.decision.decide_batch, compiled, for a batch of agents.
 *
 * The same steps, in the same order, as the numpy reference rlorca.decision.decide_batch,
 * for each agent on its own (so one agent decided alone and the same agent decided among
 * ten thousand give the same bits): neighbour selection (a grid of cells half a sensing
 * range wide), the action box, the ORCA half-planes, the park brake of an arrived agent, the
 * policy over each neighbour (its activation rlorca.policy.tanh) and the combination, the
 * back-off target, the constraint rows in action space and the QP, hard or soft (exact
 * enumeration, as rlorca.safety.filter_batch); `orca` solves RVO2's velocity LP and tracks
 * the result.
 *
 * Every name crossing the boundary is declared once, below: PARAMS (read by name from a
 * dict that rlorca.decision builds from the parameter dataclasses), STATUSES (the codes of
 * rlorca.safety.Status, passed in by name), METHODS, INPUTS and OUTPUTS (keyword buffers;
 * the module exports OUTPUTS so Python allocates them from this list).
 *
 * The robot model enters through `Model` (state layout, action box, velocity Jacobian in
 * action space, park brake, velocity tracking), chosen by the parameter `model` (an index into
 * MODELS, the names of rlorca.dynamics.MODELS): the kinematic bicycle, the unicycle and the
 * double integrator of rlorca.dynamics. Each agent has its own radius (the `radius` input; the
 * others' in `others_radius`). docs/algorithm.md says how to add a model.
 *
 * Beside it: rlorca.neighbours' searches, rlorca.obstacles' distances, and the detours round
 * parked agents of rlorca.detour (rlorca/_detour.h: detour_paths, detour_crowd).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_obstacles.h"

/* ---- names shared with Python --------------------------------------------------------- */

/* rlorca.decision.DecisionParams, then every field of the models of rlorca.dynamics.MODELS but
 * the radius (a model lacking one gets 0), then the run. */
#define PARAMS(X)                                                                                       \
    X(sensing_range) X(max_neighbours) X(time_horizon) X(standing_time_horizon) X(time_horizon_obst)    \
    X(obstacle_push)                                                                                    \
    X(standing_speed)                                                                                   \
    X(standing_responsibility) X(safety_margin) X(alpha) X(beta) X(goal_gain) X(park_decel)             \
    X(approach_decel) X(reverse_speed) X(steer_weight) X(steer_weight_range) X(nudge)                   \
    X(no_worse_than_braking) X(stopping_guard) X(stopping_blend) X(stopping_keep_turning)                                      \
    X(l_f) X(l_r) X(max_speed) X(min_speed) X(max_steer) X(max_accel) X(max_yaw_rate)                   \
    X(goal_clip) X(dt) X(method) X(model)
#define STATUSES(X) X(FREE) X(SOLVED) X(RELAXED) X(FALLBACK) X(ARRIVED) X(UNFILTERED) X(BRAKED)
#define METHODS(X) X(RL_ORCA, "rl-orca") X(RL, "rl") X(ORCA, "orca")
/* rlorca.dynamics.MODELS, in order: name in C, name in Python */
#define MODELS(X) X(BICYCLE, "bicycle") X(UNICYCLE, "unicycle") X(DOUBLE_INTEGRATOR, "double-integrator")
/* Buffers per agent: name, C type, Python struct code, width = fixed + per_k * K + per_line * L,
 * L = V + K line slots (V the static obstacle map's edges: their lines come first). */
#define INPUTS(X)                                                                                       \
    X(states, double, "d", 4, 0, 0) X(velocities, double, "d", 2, 0, 0) X(goals, double, "d", 2, 0, 0) \
    X(arrived, uint8_t, "?", 1, 0, 0) X(backing, uint8_t, "?", 1, 0, 0) X(nudges, double, "d", 1, 0, 0) \
    X(radius, double, "d", 1, 0, 0) X(skip, int64_t, "q", 1, 0, 0)
#define OUTPUTS(X)                                                                                      \
    X(actions, double, "d", 2, 0, 0) X(combined, double, "d", 2, 0, 0) X(aim, double, "d", 2, 0, 0)    \
    X(lo, double, "d", 2, 0, 0) X(hi, double, "d", 2, 0, 0) X(status, int8_t, "b", 1, 0, 0)            \
    X(violation, double, "d", 1, 0, 0) X(weight, double, "d", 1, 0, 0) X(backed, uint8_t, "?", 1, 0, 0) \
    X(count, int64_t, "q", 1, 0, 0)                                                                    \
    X(obstacle_count, int64_t, "q", 1, 0, 0) X(neighbours, int64_t, "q", 0, 1, 0)                      \
    X(lines, double, "d", 0, 0, 4) X(rows, double, "d", 0, 0, 2) X(rhs, double, "d", 0, 0, 1)                 \
    X(preferred, double, "d", 2, 0, 0) X(velocity, double, "d", 2, 0, 0)

#define AS_FIELD(name) double name;
typedef struct { PARAMS(AS_FIELD) } Params;
#undef AS_FIELD
#define AS_STATUS_FIELD(name) int8_t name;
typedef struct { STATUSES(AS_STATUS_FIELD) } Statuses;
#undef AS_STATUS_FIELD
#define AS_ENUM(name, text) METHOD_##name,
enum { METHODS(AS_ENUM) METHOD_COUNT };
#undef AS_ENUM
#define AS_ENUM(name, text) MODEL_##name,
enum { MODELS(AS_ENUM) MODEL_COUNT };
#undef AS_ENUM
#define AS_POINTER(name, ctype, code, fixed, per_k, per_line) ctype *name;
typedef struct { INPUTS(AS_POINTER) } Inputs;
typedef struct { OUTPUTS(AS_POINTER) } Outputs;
#undef AS_POINTER

#define MIN_DISTANCE 1e-3    /* [m] rlorca.combine.MIN_DISTANCE */
#define MIN_SPEED 1e-9       /* [m/s] rlorca.combine.MIN_SPEED */
#define FEASIBILITY_TOL 1e-9 /* [m/s] rlorca.safety.FEASIBILITY_TOL */
#define SOFT_TIE_WEIGHT 1e-3 /* rlorca.safety.SOFT_TIE_WEIGHT */
#define PARALLEL_TOL 1e-12   /* rlorca.safety.PARALLEL_TOL */
#define LP_EPS 1e-5          /* [m/s] rlorca.linear_program._EPS */
#define CRAWL 0.2            /* rlorca.tracking.CRAWL */
#define MAX_WIDTH 64
#define MAX_K 256

static double clampd(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* ---- the robot model: the kinematic bicycle (rlorca.dynamics.bicycle) ---------------- */

typedef struct {
    int state_size;                  /* x, y first; then whatever the model keeps */
    int heading;                     /* state index of the heading the observation frame uses */
    void (*action_scale)(const Params *p, double scale[2]);
    /* [normalised] box keeping the speed in [floor, top] over the next step */
    void (*action_box)(const Params *p, const double *state, double floor, double top, double lo[2], double hi[2]);
    /* next mean velocity ~= A a + b around the physical action a; A row-major */
    void (*velocity_jacobian)(const Params *p, const double *state, const double action[2], double a[4], double b[2]);
    /* physical action that brakes towards standing at `decel`, inside the normalised box */
    void (*park)(const Params *p, const double *state, double decel, const double lo[2], const double hi[2],
                 double action[2]);
    /* physical action that tracks the velocity `desired` (the `orca` baseline's controller) */
    void (*track)(const Params *p, const double *state, const double desired[2], double action[2]);
} Model;

static void bicycle_action_scale(const Params *p, double scale[2]) {
    scale[0] = p->max_steer;
    scale[1] = p->max_accel;
}

/* rlorca.dynamics.bicycle.accel_bounds, normalised */
static void bicycle_accel_bounds(const Params *p, const double *state, double floor, double top, double *lo,
                                 double *hi) {
    double speed = clampd(state[3], p->min_speed, p->max_speed);
    *lo = clampd((floor - speed) / p->dt, -p->max_accel, p->max_accel);
    *hi = fmin(p->max_accel, (top - speed) / p->dt);
    if (*hi < *lo) *hi = *lo;
}

static void bicycle_action_box(const Params *p, const double *state, double floor, double top, double lo[2],
                               double hi[2]) {
    double a_lo, a_hi;
    bicycle_accel_bounds(p, state, floor, top, &a_lo, &a_hi);
    lo[0] = -1.0;
    hi[0] = 1.0;
    lo[1] = a_lo / p->max_accel;
    hi[1] = a_hi / p->max_accel;
}

/* rlorca.dynamics.bicycle._distance_travelled: the signed distance [m] of a speed ramp clipped
 * to [v_min, v_max] over one step, and its derivative in the acceleration [s^2] */
static void ramp_distance(double speed, double accel, double v_min, double v_max, double dt, double *dist,
                          double *ddist) {
    double ramp_end = speed + accel * dt;
    if (ramp_end > v_max || ramp_end < v_min) {
        double bound = ramp_end > v_max ? v_max : v_min;
        double t_star = (bound - speed) / accel;
        *dist = 0.5 * (speed + bound) * t_star + bound * (dt - t_star);
        *ddist = (bound - speed) * (bound - speed) / (2.0 * accel * accel);
    } else {
        *dist = speed * dt + 0.5 * accel * dt * dt;
        *ddist = 0.5 * dt * dt;
    }
}

/* sin(h) / h and its derivative, by their series near 0 */
static void sinc_parts(double half, double *sinc, double *dsinc) {
    if (fabs(half) < 1e-3) {
        *sinc = 1.0 - half * half / 6.0;
        *dsinc = -half / 3.0 + half * half * half / 30.0;
    } else {
        *sinc = sin(half) / half;
        *dsinc = (half * cos(half) - sin(half)) / (half * half);
    }
}

/* rlorca.dynamics.bicycle.velocity_jacobian */
static void bicycle_velocity_jacobian(const Params *p, const double *state, const double action[2], double a[4],
                                      double b[2]) {
    double dt = p->dt, v_min = p->min_speed, v_max = p->max_speed, l_r = p->l_r;
    double steer = clampd(action[0], -p->max_steer, p->max_steer);
    double accel = clampd(action[1], -p->max_accel, p->max_accel);
    double speed = clampd(state[3], v_min, v_max);
    double ratio = l_r / (p->l_f + l_r);
    double beta = atan(ratio * tan(steer));
    double sin_d = sin(steer), cos_d = cos(steer);
    double dbeta = ratio / (cos_d * cos_d + ratio * ratio * sin_d * sin_d);
    double dist, ddist;
    ramp_distance(speed, accel, v_min, v_max, dt, &dist, &ddist);
    double sin_b = sin(beta), cos_b = cos(beta);
    double half = 0.5 * dist * sin_b / l_r;
    double half_a = 0.5 * ddist * sin_b / l_r;
    double half_d = 0.5 * dist * cos_b * dbeta / l_r;
    double sinc, dsinc;
    sinc_parts(half, &sinc, &dsinc);
    double chord = dist * sinc, chord_a = ddist * sinc + dist * dsinc * half_a, chord_d = dist * dsinc * half_d;
    double theta = state[2] + beta + half, ux = cos(theta), uy = sin(theta);
    double turn_d = chord * (dbeta + half_d), turn_a = chord * half_a;
    a[0] = (chord_d * ux - turn_d * uy) / dt;
    a[2] = (chord_d * uy + turn_d * ux) / dt;
    a[1] = (chord_a * ux - turn_a * uy) / dt;
    a[3] = (chord_a * uy + turn_a * ux) / dt;
    double vel_x = chord * ux / dt, vel_y = chord * uy / dt;
    b[0] = vel_x - a[0] * steer - a[1] * accel;
    b[1] = vel_y - a[2] * steer - a[3] * accel;
}

static void bicycle_park(const Params *p, const double *state, double decel, const double lo[2], const double hi[2],
                         double action[2]) {
    double stop = clampd(-state[3] / p->dt, -decel, decel);
    action[0] = 0.0;
    action[1] = clampd(stop, lo[1] * p->max_accel, hi[1] * p->max_accel);
}

/* numpy's floor remainder, as rlorca.tracking.wrap_angle takes it */
static double wrap_angle(double angle) {
    double m = fmod(angle + M_PI, 2.0 * M_PI);
    if (m != 0.0 && m < 0.0) m += 2.0 * M_PI;
    return m - M_PI;
}

/* rlorca.tracking.track_velocity */
static void bicycle_track(const Params *p, const double *state, const double desired[2], double action[2]) {
    double speed_des = sqrt(desired[0] * desired[0] + desired[1] * desired[1]);
    double error = speed_des > 1e-9 ? wrap_angle(atan2(desired[1], desired[0]) - state[2]) : 0.0;
    double ratio = p->l_r / (p->l_f + p->l_r);
    double max_slip = atan(ratio * tan(p->max_steer));
    double beta = clampd(error, -max_slip, max_slip);
    action[0] = atan(tan(beta) * (p->l_f + p->l_r) / p->l_r);
    double target = speed_des * fmax(cos(error), CRAWL), lo, hi;
    bicycle_accel_bounds(p, state, 0.0, p->max_speed, &lo, &hi);
    action[1] = clampd((target - state[3]) / p->dt, lo, hi);
}

static const Model BICYCLE = {4, 2, bicycle_action_scale, bicycle_action_box, bicycle_velocity_jacobian,
                              bicycle_park, bicycle_track};

/* ---- the robot model: differential drive (rlorca.dynamics.unicycle) ------------------------ */

static void unicycle_action_scale(const Params *p, double scale[2]) {
    scale[0] = p->max_yaw_rate;
    scale[1] = p->max_accel;
}

/* UnicycleParams.velocity_jacobian */
static void unicycle_velocity_jacobian(const Params *p, const double *state, const double action[2], double a[4],
                                       double b[2]) {
    double dt = p->dt;
    double omega = clampd(action[0], -p->max_yaw_rate, p->max_yaw_rate);
    double accel = clampd(action[1], -p->max_accel, p->max_accel);
    double speed = clampd(state[3], p->min_speed, p->max_speed), dist, ddist, sinc, dsinc;
    ramp_distance(speed, accel, p->min_speed, p->max_speed, dt, &dist, &ddist);
    double half = 0.5 * omega * dt;
    sinc_parts(half, &sinc, &dsinc);
    double chord = dist * sinc, chord_w = dist * dsinc * 0.5 * dt, chord_a = ddist * sinc;
    double theta = state[2] + half, ux = cos(theta), uy = sin(theta), turn_w = chord * 0.5 * dt;
    a[0] = (chord_w * ux - turn_w * uy) / dt;
    a[2] = (chord_w * uy + turn_w * ux) / dt;
    a[1] = chord_a * ux / dt;
    a[3] = chord_a * uy / dt;
    double vel_x = chord * ux / dt, vel_y = chord * uy / dt;
    b[0] = vel_x - a[0] * omega - a[1] * accel;
    b[1] = vel_y - a[2] * omega - a[3] * accel;
}

/* UnicycleParams.track */
static void unicycle_track(const Params *p, const double *state, const double desired[2], double action[2]) {
    double speed_des = hypot(desired[0], desired[1]);
    double error = speed_des > 1e-9 ? wrap_angle(atan2(desired[1], desired[0]) - state[2]) : 0.0;
    action[0] = clampd(error / p->dt, -p->max_yaw_rate, p->max_yaw_rate);
    double target = speed_des * fmax(cos(error), 0.0), lo, hi;
    bicycle_accel_bounds(p, state, 0.0, p->max_speed, &lo, &hi);
    action[1] = clampd((target - state[3]) / p->dt, lo, hi);
}

/* the box and the park brake are the bicycle's: any turn, the speed ramp bounded */
static const Model UNICYCLE = {4, 2, unicycle_action_scale, bicycle_action_box, unicycle_velocity_jacobian,
                               bicycle_park, unicycle_track};

/* ---- the robot model: the double integrator (rlorca.dynamics.double_integrator) ------------- */

static void double_integrator_action_scale(const Params *p, double scale[2]) {
    scale[0] = p->max_accel;
    scale[1] = p->max_accel;
}

/* DoubleIntegratorParams.action_box: inside the largest square in the disc |a| <= max_accel */
static void double_integrator_action_box(const Params *p, const double *state, double floor, double top,
                                         double lo[2], double hi[2]) {
    bicycle_action_box(p, state, fmax(floor, 0.0), top, lo, hi);
    lo[0] = -M_SQRT1_2;
    hi[0] = M_SQRT1_2;
    lo[1] = clampd(lo[1], -M_SQRT1_2, M_SQRT1_2);
    hi[1] = clampd(hi[1], lo[1], M_SQRT1_2);
}

/* v scaled onto the disc of radius `bound`, and the derivative of that map (row-major) */
static void clip_norm(const double v[2], double bound, double out[2], double d[4]) {
    double norm = hypot(v[0], v[1]);
    if (norm > bound) {
        double k = bound / norm, hx = v[0] / norm, hy = v[1] / norm;
        out[0] = v[0] * k;
        out[1] = v[1] * k;
        d[0] = k * (1.0 - hx * hx);
        d[1] = -k * hx * hy;
        d[2] = -k * hy * hx;
        d[3] = k * (1.0 - hy * hy);
    } else {
        out[0] = v[0];
        out[1] = v[1];
        d[0] = d[3] = 1.0;
        d[1] = d[2] = 0.0;
    }
}

/* DoubleIntegratorParams.velocity_jacobian: mean velocity (w + w_end) / 2, with the slope
 * below the speed limit (the clip's own derivative there is blind to braking: see the Python) */
static void double_integrator_velocity_jacobian(const Params *p, const double *state, const double action[2],
                                                double a[4], double b[2]) {
    double dt = p->dt, acc[2], d_acc[4], w_end[2], d_end[4];
    clip_norm(action, p->max_accel, acc, d_acc);
    double ux = cos(state[2]), uy = sin(state[2]), speed = clampd(state[3], 0.0, p->max_speed);
    double wx = speed * ux, wy = speed * uy;
    double raw[2] = {wx + dt * (acc[1] * ux + acc[0] * -uy), wy + dt * (acc[1] * uy + acc[0] * ux)};
    clip_norm(raw, p->max_speed, w_end, d_end);
    /* frame: column 0 = n (across), column 1 = u (along) */
    double df[4] = {-uy, ux, ux, uy};
    for (int r = 0; r < 2; ++r)
        for (int c = 0; c < 2; ++c)
            a[2 * r + c] = 0.5 * dt * (df[2 * r] * d_acc[c] + df[2 * r + 1] * d_acc[2 + c]);
    b[0] = 0.5 * (wx + w_end[0]) - a[0] * action[0] - a[1] * action[1];
    b[1] = 0.5 * (wy + w_end[1]) - a[2] * action[0] - a[3] * action[1];
}

/* DoubleIntegratorParams.track: the acceleration that reaches `desired` in one step, on the disc */
static void double_integrator_track(const Params *p, const double *state, const double desired[2],
                                    double action[2]) {
    double ux = cos(state[2]), uy = sin(state[2]), speed = clampd(state[3], 0.0, p->max_speed), d[4];
    double ax = (desired[0] - speed * ux) / p->dt, ay = (desired[1] - speed * uy) / p->dt;
    double body[2] = {-uy * ax + ux * ay, ux * ax + uy * ay};
    clip_norm(body, p->max_accel, action, d);
}

static const Model DOUBLE_INTEGRATOR = {4, 2, double_integrator_action_scale, double_integrator_action_box,
                                        double_integrator_velocity_jacobian, bicycle_park, double_integrator_track};

#define AS_MODEL(name, text) &name,
static const Model *const MODEL_TABLE[MODEL_COUNT] = {MODELS(AS_MODEL)};
#undef AS_MODEL

/* ---- the decision's parts ----------------------------------------------------------------- */

/* rlorca.orca.orca_lines for one neighbour: line = (point x, y, direction x, y) */
static void orca_line(double px, double py, double vx, double vy, double comb, double qx, double qy, double qvx,
                      double qvy, double tau, double dt, double share, double *line) {
    double rx = qx - px, ry = qy - py, rvx = vx - qvx, rvy = vy - qvy;
    double comb_sq = comb * comb, dist_sq = rx * rx + ry * ry;
    int colliding = dist_sq <= comb_sq;
    double inv_tau = colliding ? 1.0 / dt : 1.0 / tau;
    double wx = rvx - inv_tau * rx, wy = rvy - inv_tau * ry;
    double w_sq = wx * wx + wy * wy, dot1 = wx * rx + wy * ry;
    if (colliding || (dot1 < 0.0 && dot1 * dot1 > comb_sq * w_sq)) {
        double w_len = sqrt(w_sq), ux = 1.0, uy = 0.0;
        if (w_len > 0.0) {
            ux = wx / w_len;
            uy = wy / w_len;
        } else if (dist_sq > 0.0) {
            double norm = sqrt(dist_sq);
            ux = -rx / norm;
            uy = -ry / norm;
        }
        double grow = comb * inv_tau - w_len;
        line[0] = vx + share * grow * ux;
        line[1] = vy + share * grow * uy;
        line[2] = uy;
        line[3] = -ux;
        return;
    }
    double leg = sqrt(dist_sq - comb_sq), dx, dy;
    if (rx * wy - ry * wx > 0.0) { /* left leg */
        dx = (rx * leg - ry * comb) / dist_sq;
        dy = (rx * comb + ry * leg) / dist_sq;
    } else { /* right leg */
        dx = -(rx * leg + ry * comb) / dist_sq;
        dy = -(-rx * comb + ry * leg) / dist_sq;
    }
    double dot2 = rvx * dx + rvy * dy;
    line[0] = vx + share * (dot2 * dx - rvx);
    line[1] = vy + share * (dot2 * dy - rvy);
    line[2] = dx;
    line[3] = dy;
}

/* rlorca.combine.pseudo_distance; (px, py) = p_i - p_j, (vx, vy) = v_j. Lengths as the
 * reference takes them, sqrt(x^2 + y^2) (not hypot: slower, and other bits). */
static double pseudo_distance(double px, double py, double vx, double vy, double beta) {
    double speed = sqrt(vx * vx + vy * vy);
    if (speed <= MIN_SPEED) return sqrt(px * px + py * py);
    double along = (px * vx + py * vy) / speed;
    if (along < 0.0) return sqrt(px * px + py * py);
    double across = (px * vy - py * vx) / speed, shortened = exp(-beta * speed) * along;
    return sqrt(across * across + shortened * shortened);
}

typedef struct {
    const int64_t *widths; /* layer widths, 8 ... 2 */
    Py_ssize_t layers;     /* number of weight layers */
    const double *theta;   /* rlorca.policy.Policy.flat() */
    const double *inv_scale;
} Policy;

/* The loops that vectorise are also compiled for AVX2, chosen at run time where the CPU has it
 * (GCC's function multi-versioning, x86-64 Linux): with no FMA contraction (setup.py builds
 * with -ffp-contract=off) and no reassociation the wider vectors compute the same operations on
 * each element, so the same bits as the baseline SSE2 build. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && defined(__GLIBC__)
#define VECTOR_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define VECTOR_CLONES
#endif

/* rlorca.policy.tanh, the policy's activation, operation for operation (so the same bits):
 * sign(x) (P(-r) - 2^k P(r)) / (P(-r) + 2^k P(r)), exp(-2|x|) = 2^k e^r, e^r ~ P(r) / P(-r) the
 * [6/6] Pade approximant. No branch and no libm call, so the compiler vectorises it. */
#define TANH_SATURATION 20.0
#define LOG2E 1.4426950408889634
#define LN2_HI 6.93145751953125e-1
#define LN2_LO 1.42860682030941723212e-6
#define ROUND_MAGIC 6755399441055744.0 /* 1.5 * 2^52 */
static inline double policy_tanh(double x) {
    double a = fabs(x);
    a = a > TANH_SATURATION ? TANH_SATURATION : a; /* NaN stays NaN */
    double y = -2.0 * a;
    double shifted = y * LOG2E + ROUND_MAGIC, k = shifted - ROUND_MAGIC; /* k = round(y / ln 2) in [-58, 0] */
    double r = (y - k * LN2_HI) - k * LN2_LO, z = r * r;
    double even = ((z + 840.0) * z + 75600.0) * z + 665280.0;
    double odd = r * ((42.0 * z + 10080.0) * z + 332640.0);
    /* 2^k from the integer k in the low bits of `shifted` (ldexp, exactly) */
    uint64_t bits, magic_bits, two_k_bits;
    double magic = ROUND_MAGIC, two_k;
    memcpy(&bits, &shifted, sizeof bits);
    memcpy(&magic_bits, &magic, sizeof magic_bits);
    two_k_bits = (bits - magic_bits + 1023u) << 52;
    memcpy(&two_k, &two_k_bits, sizeof two_k);
    double up = (even + odd) * two_k, down = even - odd;
    return copysign((down - up) / (down + up), x);
}

/* The MLP of rlorca.policy.Policy.network on `rows` input rows of 8 (in[rows * 8]) that
 * share their first four entries (the agent's own part, summed once: the sums run in the
 * same order as row by row, so the bits are the same); act[rows * 2] = the outputs. Each
 * layer runs over all rows at once, the outputs innermost, then the activation over the
 * whole block: loops the compiler vectorises. */
/* Four doubles as one value (GCC's and clang's vector extension): element by element the same
 * operations as four scalars, so the same bits, in whatever registers the target has. */
typedef double Vec4 __attribute__((vector_size(4 * sizeof(double))));
typedef double Vec2 __attribute__((vector_size(2 * sizeof(double))));
#define LOAD(type, p) ({ type _v; memcpy(&_v, (p), sizeof _v); _v; })
#define STORE(p, v) do { __typeof__(v) _v = (v); memcpy((p), &_v, sizeof _v); } while (0)

/* One layer before its activation: out[r n_out + o] = init[o] + the sum over i in [from, n_in)
 * of x[r width + i] w[i n_out + o], in that order, + bias[o]; n_out a multiple of 4, a row's
 * sums in n_out / 4 vectors */
static inline __attribute__((always_inline)) void dense_rows4(double *out, const double *init, const double *x,
                                                             int width, int from, int n_in, int n_out,
                                                             const double *w, const double *bias, int rows) {
    for (int r = 0; r < rows; ++r) {
        Vec4 acc[MAX_WIDTH / 4];
        for (int o = 0; o < n_out / 4; ++o) acc[o] = LOAD(Vec4, init + 4 * o);
        const double *xr = x + r * width;
        for (int i = from; i < n_in; ++i) {
            double xi = xr[i];
            const double *wi = w + i * n_out;
            for (int o = 0; o < n_out / 4; ++o) acc[o] += xi * LOAD(Vec4, wi + 4 * o);
        }
        for (int o = 0; o < n_out / 4; ++o) STORE(out + r * n_out + 4 * o, acc[o] + LOAD(Vec4, bias + 4 * o));
    }
}

/* the same for two outputs, a row's two sums in one vector */
static inline __attribute__((always_inline)) void dense_rows2(double *out, const double *init, const double *x,
                                                             int width, int from, int n_in, const double *w,
                                                             const double *bias, int rows) {
    Vec2 start = LOAD(Vec2, init), b = LOAD(Vec2, bias);
    for (int r = 0; r < rows; ++r) {
        Vec2 acc = start;
        const double *xr = x + r * width;
        for (int i = from; i < n_in; ++i) acc += xr[i] * LOAD(Vec2, w + 2 * i);
        STORE(out + 2 * r, acc + b);
    }
}

/* any other width, one output at a time */
static inline __attribute__((always_inline)) void dense_rows(double *out, const double *init, const double *x,
                                                            int width, int from, int n_in, int n_out,
                                                            const double *w, const double *bias, int rows) {
    for (int r = 0; r < rows; ++r) {
        double acc[MAX_WIDTH];
        for (int o = 0; o < n_out; ++o) acc[o] = init[o];
        const double *xr = x + r * width;
        for (int i = from; i < n_in; ++i) {
            double xi = xr[i];
            const double *wi = w + i * n_out;
            for (int o = 0; o < n_out; ++o) acc[o] += xi * wi[o];
        }
        for (int o = 0; o < n_out; ++o) out[r * n_out + o] = acc[o] + bias[o];
    }
}

VECTOR_CLONES static void policy_network(const Policy *pol, const double *in, int rows, double *act) {
    double a[MAX_K * MAX_WIDTH], b[MAX_K * MAX_WIDTH];
    const double *w = pol->theta;
    const double *x = in;
    int width = 8;
    for (Py_ssize_t l = 0; l < pol->layers; ++l) {
        int n_in = (int)pol->widths[l], n_out = (int)pol->widths[l + 1];
        const double *bias = w + n_in * n_out;
        double *out = l % 2 == 0 ? a : b;
        int from = 0;
        double init[MAX_WIDTH] = {0.0}; /* where each row's sums start */
        if (l == 0) { /* the own part, once for all rows */
            for (int i = 0; i < 4; ++i)
                for (int o = 0; o < n_out; ++o) init[o] += x[i] * w[i * n_out + o];
            from = 4;
        }
        if (n_out == 16) /* the paper's width, compiled for it: the sums stay in registers */
            dense_rows4(out, init, x, width, from, n_in, 16, w, bias, rows);
        else if (n_out == 2)
            dense_rows2(out, init, x, width, from, n_in, w, bias, rows);
        else if (n_out % 4 == 0)
            dense_rows4(out, init, x, width, from, n_in, n_out, w, bias, rows);
        else
            dense_rows(out, init, x, width, from, n_in, n_out, w, bias, rows);
        for (int q = 0; q < rows * n_out; ++q) out[q] = policy_tanh(out[q]);
        x = out;
        width = n_out;
        w = bias + n_out;
    }
    for (int r = 0; r < rows; ++r) {
        act[2 * r] = x[r * width];
        act[2 * r + 1] = x[r * width + 1];
    }
}

/* Step 2 of the paper: the policy's action for each neighbour (the observation table of
 * rlorca.observation through Policy.preprocess) combined with weights exp(-alpha D) / D
 * (rlorca.combine). k = 0: the absent neighbour stands in. Returns the normalised action. */
static void policy_action(const Params *p, const Model *m, const Policy *pol, const double *state,
                          const double *vel, const double *goal, const double *nbr_p, const double *nbr_v,
                          int k, double comb[2]) {
    double x = state[0], y = state[1], psi = state[m->heading], vx = vel[0], vy = vel[1];
    const double *inv = pol->inv_scale;
    double c = cos(psi), s = sin(psi), gdx = goal[0] - x, gdy = goal[1] - y;
    double gdist = sqrt(gdx * gdx + gdy * gdy), clip = p->goal_clip;
    double shrink = clip / (gdist > clip ? gdist : clip);
    double own[4] = {(c * gdx + s * gdy) * shrink * inv[0], (-s * gdx + c * gdy) * shrink * inv[1],
                     (c * vx + s * vy) * inv[2], (-s * vx + c * vy) * inv[3]};
    int n_rows = k > 0 ? k : 1;
    double log_w[MAX_K], act[2 * MAX_K], in[8 * MAX_K];
    for (int j = 0; j < n_rows; ++j) {
        double qx = x - p->sensing_range * c, qy = y - p->sensing_range * s, qvx = 0.0, qvy = 0.0;
        if (k > 0) {
            qx = nbr_p[2 * j];
            qy = nbr_p[2 * j + 1];
            qvx = nbr_v[2 * j];
            qvy = nbr_v[2 * j + 1];
        }
        double rx = qx - x, ry = qy - y, *row = in + 8 * j;
        memcpy(row, own, sizeof own);
        row[4] = (c * rx + s * ry) * inv[4];
        row[5] = (-s * rx + c * ry) * inv[5];
        row[6] = (c * qvx + s * qvy) * inv[6];
        row[7] = (-s * qvx + c * qvy) * inv[7];
        double d = pseudo_distance(-rx, -ry, qvx, qvy, p->beta);
        if (!(d > MIN_DISTANCE)) d = MIN_DISTANCE;
        log_w[j] = -p->alpha * d - log(d);
    }
    policy_network(pol, in, n_rows, act);
    /* rlorca.combine.combination_weights: in log space relative to the largest */
    double top = log_w[0], total = 0.0, wts[MAX_K];
    for (int j = 1; j < n_rows; ++j) top = log_w[j] > top ? log_w[j] : top;
    for (int j = 0; j < n_rows; ++j) {
        wts[j] = exp(log_w[j] - top);
        total += wts[j];
    }
    comb[0] = comb[1] = 0.0;
    for (int j = 0; j < n_rows; ++j) {
        double wj = wts[j] / total;
        comb[0] += wj * act[2 * j];
        comb[1] += wj * act[2 * j + 1];
    }
}

/* rlorca.decision.qp_steer_weights for one agent */
static double qp_steer_weight(const Params *p, const double *state, const double *nbr_p, const double *nbr_v, int k,
                              int backing) {
    if (backing) return 1.0;
    double reach_sq = p->steer_weight_range * p->steer_weight_range, standing_sq = p->standing_speed * p->standing_speed;
    for (int j = 0; j < k; ++j) {
        double dx = nbr_p[2 * j] - state[0], dy = nbr_p[2 * j + 1] - state[1];
        double vx = nbr_v[2 * j], vy = nbr_v[2 * j + 1];
        if (vx * vx + vy * vy < standing_sq && dx * dx + dy * dy < reach_sq) return 1.0;
    }
    return p->steer_weight;
}

/* rlorca.safety.max_violation: the largest h - g u of k rows, 0 when all are met */
static double rows_violation(const double *g0, const double *g1, const double *hh, int k, double x, double y) {
    double worst = 0.0;
    for (int r = 0; r < k; ++r) {
        double v = hh[r] - g0[r] * x - g1[r] * y;
        worst = v > worst ? v : worst;
    }
    return worst;
}

/* The crossing of the lines g . u = f number a and b (rlorca.safety._crossings); 0 when parallel */
static int crossing(const double *lg0, const double *lg1, const double *lf, int a, int b, double *x, double *y) {
    double det = lg0[a] * lg1[b] - lg1[a] * lg0[b];
    if (!(fabs(det) > 1e-12)) return 0;
    *x = (lf[a] * lg1[b] - lg1[a] * lf[b]) / det;
    *y = (lg0[a] * lf[b] - lf[a] * lg0[b]) / det;
    return 1;
}

/* every g . u >= f - FEASIBILITY_TOL of n lines */
static int meets(const double *lg0, const double *lg1, const double *lf, int n, double x, double y) {
    for (int q = 0; q < n; ++q)
        if (!(x * lg0[q] + y * lg1[q] >= lf[q] - FEASIBILITY_TOL)) return 0;
    return 1;
}

/* the largest violation h - g u of k rows (no floor at 0), or more than `bound` once it exceeds it */
static double violation_above(const double *g0, const double *g1, const double *hh, int k, double x, double y,
                              double bound) {
    double worst = -INFINITY;
    for (int r = 0; r < k; ++r) {
        double v = hh[r] - (x * g0[r] + y * g1[r]);
        worst = v > worst ? v : worst;
        if (worst > bound) break;
    }
    return worst;
}

#define TIES 64 /* minimisers remembered from the first pass; more: found again by a second */

#define CROSSING_CHUNK 64 /* crossings sifted at a time */

/* Up to four lines c x >= f or c y >= f of keep (cx or cy the c, far_x or far_y the f less
 * FEASIBILITY_TOL and a margin; -infinity: no line) that rule crossings out before the division */
typedef struct {
    double cx[4], far_x[4], cy[4], far_y[4];
} Sieve;

/* The lines b in [from, to) whose crossing with line a least_violation goes on to compute,
 * written to kept (returns how many): not parallel to a, and not outside a sieve line (a
 * crossing outside one would fail meets()). Without a branch (whether one is kept is a coin
 * toss to the branch predictor): a loop the compiler vectorises, then the kept ones gathered. */
VECTOR_CLONES static int sift_crossings(const double *restrict lg0, const double *restrict lg1,
                                        const double *restrict lf, int a, int from, int to, const Sieve *sieve,
                                        int *restrict kept) {
    unsigned char ok[CROSSING_CHUNK];
    double g0a = lg0[a], g1a = lg1[a], fa = lf[a];
    for (Py_ssize_t b = from; b < to; ++b) {
        double det = g0a * lg1[b] - g1a * lg0[b], size = fabs(det);
        double num_x = fa * lg1[b] - g1a * lf[b], num_y = g0a * lf[b] - fa * lg0[b];
        double sx = det > 0.0 ? num_x : -num_x, sy = det > 0.0 ? num_y : -num_y;
        int out = !(size > 1e-12);
        for (int q = 0; q < 4; ++q)
            out |= (sieve->cx[q] * sx < sieve->far_x[q] * size) | (sieve->cy[q] * sy < sieve->far_y[q] * size);
        ok[b - from] = !out;
    }
    int n_kept = 0;
    for (int b = from; b < to; ++b) {
        kept[n_kept] = b;
        n_kept += ok[b - from];
    }
    return n_kept;
}

/* rlorca.safety.least_violation, the same candidates in the same order: the u minimising the
 * largest violation of k rows over the set `keep` (n_keep lines g . u >= f, stored first in
 * lg0, lg1, lf), nearest `aim` among the minimisers. The lines where two violations are equal
 * are written after keep's (room for n_keep + k (k - 1) / 2 lines), and the minimisers' set
 * (keep's lines and the rows within the least violation) to sg0, sg1, sh (n_keep + k); ties
 * holds 2 TIES doubles; `bound` is the largest violation at some point of keep. Returns 0 when
 * keep has no corner. */
static int least_violation(const double *g0, const double *g1, const double *hh, int k, double *lg0, double *lg1,
                           double *lf, int n_keep, double *sg0, double *sg1, double *sh, double *ties,
                           double bound, const double aim[2], double best[2]) {
    int n = n_keep;
    for (int i = 0; i < k; ++i)
        for (int j = i + 1; j < k; ++j, ++n) { /* violation i = violation j */
            lg0[n] = g0[i] - g0[j];
            lg1[n] = g1[i] - g1[j];
            lf[n] = hh[i] - hh[j];
        }
    /* the least largest violation over the crossings inside keep, and the crossings that have it;
     * `bound` (a point of keep's largest violation, plus more than rounding) rules out a crossing
     * that violates more before the least so far does */
    double least = INFINITY, x, y, cut = bound + 1e-9;
    int any = 0, n_ties = 0;
    /* keep's first lines in x or y alone (the box's), c x >= f or c y >= f: a crossing
     * x = num / det with c num sgn(det) < (f - FEASIBILITY_TOL - margin) |det| fails meets()
     * whatever the rounding of the division (the margin, 1e-12 (1 + |f|), is far more than it),
     * so it is out before any division; y the same (sift_crossings) */
    Sieve sieve;
    for (int q = 0, open = 1; q < 4; ++q) { /* the first lines, while they lie along x or y */
        int along_x = open && q < n_keep && lg1[q] == 0.0, along_y = open && q < n_keep && !along_x && lg0[q] == 0.0;
        open = along_x || along_y;
        double margin = q < n_keep ? lf[q] - FEASIBILITY_TOL - 1e-12 * (1.0 + fabs(lf[q])) : 0.0;
        sieve.cx[q] = along_x ? lg0[q] : 0.0;
        sieve.far_x[q] = along_x ? margin : -INFINITY;
        sieve.cy[q] = along_y ? lg1[q] : 0.0;
        sieve.far_y[q] = along_y ? margin : -INFINITY;
    }
    int kept[CROSSING_CHUNK];
    for (int a = 0; a < n; ++a)
        for (int from = a + 1; from < n; from += CROSSING_CHUNK) {
            int to = from + CROSSING_CHUNK < n ? from + CROSSING_CHUNK : n;
            int n_kept = sift_crossings(lg0, lg1, lf, a, from, to, &sieve, kept);
            for (int s = 0; s < n_kept; ++s) {
                int b = kept[s];
                double det = lg0[a] * lg1[b] - lg1[a] * lg0[b];
                x = (lf[a] * lg1[b] - lg1[a] * lf[b]) / det; /* crossing(), as it computes them */
                y = (lg0[a] * lf[b] - lf[a] * lg0[b]) / det;
                if (!meets(lg0, lg1, lf, n_keep, x, y)) continue;
                double limit = any ? least : cut, worst = violation_above(g0, g1, hh, k, x, y, limit);
                if (worst > limit) continue; /* no minimiser */
                if (!any || worst < least) {
                    least = worst;
                    n_ties = 0;
                }
                any = 1;
                if (n_ties < TIES) {
                    ties[2 * n_ties] = x;
                    ties[2 * n_ties + 1] = y;
                }
                ++n_ties;
            }
        }
    if (!any) return 0;
    /* the minimisers: keep, and every row violated by at most the least largest violation */
    int m = n_keep + k;
    memcpy(sg0, lg0, n_keep * sizeof(double));
    memcpy(sg1, lg1, n_keep * sizeof(double));
    memcpy(sh, lf, n_keep * sizeof(double));
    for (int r = 0; r < k; ++r) {
        sg0[n_keep + r] = g0[r];
        sg1[n_keep + r] = g1[r];
        sh[n_keep + r] = hh[r] - least;
    }
    double best_d = INFINITY;
#define NEAR(cx, cy)                                                                                  \
    do {                                                                                              \
        double _x = (cx), _y = (cy), _d = (_x - aim[0]) * (_x - aim[0]) + (_y - aim[1]) * (_y - aim[1]); \
        if (_d < best_d && meets(sg0, sg1, sh, m, _x, _y)) {                                          \
            best_d = _d;                                                                              \
            best[0] = _x;                                                                             \
            best[1] = _y;                                                                             \
        }                                                                                             \
    } while (0)
    NEAR(aim[0], aim[1]);
    for (int l = 0; l < m; ++l) { /* the aim's foot on each boundary */
        double norm = sg0[l] * sg0[l] + sg1[l] * sg1[l];
        if (norm > 1e-12) {
            double t = (sh[l] - (sg0[l] * aim[0] + sg1[l] * aim[1])) / norm;
            NEAR(aim[0] + t * sg0[l], aim[1] + t * sg1[l]);
        }
    }
    for (int a = 0; a < m; ++a)
        for (int b = a + 1; b < m; ++b)
            if (crossing(sg0, sg1, sh, a, b, &x, &y)) NEAR(x, y);
    if (n_ties <= TIES) { /* the minimisers found above */
        for (int t = 0; t < n_ties; ++t) NEAR(ties[2 * t], ties[2 * t + 1]);
    } else {
        for (int a = 0; a < n; ++a)
            for (int b = a + 1; b < n; ++b)
                if (crossing(lg0, lg1, lf, a, b, &x, &y) && violation_above(g0, g1, hh, k, x, y, least) <= least &&
                    meets(lg0, lg1, lf, n_keep, x, y))
                    NEAR(x, y);
    }
#undef NEAR
    return best_d < INFINITY;
}

/* rlorca.safety.kept_whole: least_violation with the first `hard` of the k rows kept whole:
 * their least largest violation t over keep first (the n_keep lines in lg0, lg1, lf), then
 * the others' over keep and those rows at h - t. Scratch as least_violation's; returns 0
 * when keep has no corner. */
static int kept_whole(const double *g0, const double *g1, const double *hh, int k, int hard, double *lg0,
                      double *lg1, double *lf, int n_keep, double *sg0, double *sg1, double *sh, double *ties,
                      const double inside[2], const double aim[2], double best[2]) {
    if (hard <= 0 || hard >= k)
        return least_violation(g0, g1, hh, k, lg0, lg1, lf, n_keep, sg0, sg1, sh, ties,
                               violation_above(g0, g1, hh, k, inside[0], inside[1], INFINITY), aim, best);
    double first[2];
    if (!least_violation(g0, g1, hh, hard, lg0, lg1, lf, n_keep, sg0, sg1, sh, ties,
                         violation_above(g0, g1, hh, hard, inside[0], inside[1], INFINITY), aim, first))
        return 0;
    double t = rows_violation(g0, g1, hh, hard, first[0], first[1]);
    for (int r = 0; r < hard; ++r) { /* the obstacles' rows, violated no more than t */
        lg0[n_keep + r] = g0[r];
        lg1[n_keep + r] = g1[r];
        lf[n_keep + r] = hh[r] - t;
    }
    if (least_violation(g0 + hard, g1 + hard, hh + hard, k - hard, lg0, lg1, lf, n_keep + hard, sg0, sg1, sh, ties,
                        violation_above(g0 + hard, g1 + hard, hh + hard, k - hard, first[0], first[1], INFINITY),
                        aim, best))
        return 1;
    best[0] = first[0];
    best[1] = first[1];
    return 1;
}

/* rlorca.safety.relaxed_action, plain distance, for k rows that leave no room in the box: the
 * least largest violation of the rows after the first `hard` (the static obstacles'), those
 * kept whole (rlorca.safety.kept_whole), among the actions that violate no row more than
 * `brake` (clipped to the box) does, then moved towards the brake action should rounding have
 * left it worse (rlorca.safety.toward_brake); with no corner, the brake action or the start.
 * scratch holds 3 (4 + 2 k + k (k - 1) / 2) + 3 (4 + 2 k) + k + 2 TIES doubles. Returns the
 * status, the action in best. */
static int8_t qp_relaxed(const Statuses *st, const double *g0, const double *g1, const double *hh, int k, int hard,
                         const double lo[2], const double hi[2], const double aim[2], const double start[2],
                         const double brake_in[2], double best[2], double *scratch) {
    /* brake_in NULL: no floors, RVO2's plain least violation (rlorca.safety, brake=None) */
    int floored = brake_in != NULL;
    double b[2] = {clampd(floored && isfinite(brake_in[0]) ? brake_in[0] : 0.0, lo[0], hi[0]),
                   clampd(floored && isfinite(brake_in[1]) ? brake_in[1] : -1.0, lo[1], hi[1])};
    size_t lines = 4 + 2 * (size_t)k + (size_t)k * (k - 1) / 2, kept = 4 + 2 * (size_t)k;
    double *lg0 = scratch, *lg1 = lg0 + lines, *lf = lg1 + lines;
    double *sg0 = lf + lines, *sg1 = sg0 + kept, *sh = sg1 + kept, *floors = sh + kept, *ties = floors + k;
    const double box[4][3] = {{1.0, 0.0, lo[0]}, {-1.0, 0.0, -hi[0]}, {0.0, 1.0, lo[1]}, {0.0, -1.0, -hi[1]}};
    int n_keep = 0;
    for (int e = 0; e < 4; ++e)
        if (isfinite(box[e][2])) {
            lg0[n_keep] = box[e][0];
            lg1[n_keep] = box[e][1];
            lf[n_keep++] = box[e][2];
        }
    for (int r = 0; r < k && floored; ++r) { /* rlorca.safety.brake_floors: no worse than the brake action */
        double at_brake = g0[r] * b[0] + g1[r] * b[1];
        floors[r] = at_brake < hh[r] ? at_brake : hh[r];
        lg0[n_keep] = g0[r];
        lg1[n_keep] = g1[r];
        lf[n_keep++] = floors[r];
    }
    if (kept_whole(g0, g1, hh, k, hard, lg0, lg1, lf, n_keep, sg0, sg1, sh, ties, b, aim, best)) { /* b is in keep */
        double u[2] = {clampd(best[0], lo[0], hi[0]), clampd(best[1], lo[1], hi[1])};
        double d0 = u[0] - b[0], d1 = u[1] - b[1], s = 1.0;
        for (int r = 0; r < k && floored; ++r) { /* rlorca.safety.toward_brake */
            if (g0[r] * u[0] + g1[r] * u[1] >= floors[r] - FEASIBILITY_TOL) continue;
            double worse = g0[r] * d0 + g1[r] * d1, room = g0[r] * b[0] + g1[r] * b[1] - floors[r];
            room = 0.0 > room ? 0.0 : room;
            double reach = room / -worse;
            s = reach < s ? reach : s;
        }
        best[0] = s >= 1.0 ? u[0] : b[0] + s * d0;
        best[1] = s >= 1.0 ? u[1] : b[1] + s * d1;
        return st->RELAXED;
    }
    /* no corner: the start where it is no worse than braking for every row and violates less */
    int start_ok = 1;
    for (int r = 0; r < k && start_ok && floored; ++r) start_ok = g0[r] * start[0] + g1[r] * start[1] >= floors[r];
    int start_wins = start_ok && rows_violation(g0, g1, hh, k, start[0], start[1]) < rows_violation(g0, g1, hh, k, b[0], b[1]);
    best[0] = start_wins ? start[0] : b[0];
    best[1] = start_wins ? start[1] : b[1];
    return st->FALLBACK;
}

/* Doubles of scratch memory qp_solve needs for k rows */
static size_t qp_scratch_size(size_t k) {
    return 3 * (k + 4) + 3 * (4 + 2 * k + k * (k - 1) / 2) + 3 * (4 + 2 * k) + k + 2 * TIES;
}

/* Whether (x, y) meets every one of n rows g u - h >= -FEASIBILITY_TOL. *blocker, the row that
 * failed last, is tried first: a point near the last one rejected most often fails the same
 * row, and whichever row is tried first the answer is the same. */
static inline int rows_met(const double *g0, const double *g1, const double *hh, int n, double x, double y,
                           int *blocker) {
    int b = *blocker;
    if (!(g0[b] * x + g1[b] * y - hh[b] >= -FEASIBILITY_TOL)) return 0;
    for (int r = 0; r < n; ++r)
        if (!(g0[r] * x + g1[r] * y - hh[r] >= -FEASIBILITY_TOL)) {
            *blocker = r;
            return 0;
        }
    return 1;
}

/* The QP of rlorca.safety.filter_batch: with two unknowns its solution is the aim, the aim's
 * projection onto one boundary, or a crossing of two (rows or box edges); the nearest
 * feasible candidate wins. When none is feasible the constraints are not: qp_relaxed takes
 * the least largest violation no worse than `brake` for any row (rlorca.safety.relaxed_action).
 * The steering weight w is taken as rlorca.safety does: the plain problem in (sqrt(w)
 * u_steer, u_accel). Returns the status (SOLVED, RELAXED or FALLBACK) with the action in best
 * and the largest violation of the rows; scratch: qp_scratch_size(k) doubles. */
static int8_t qp_solve(const Statuses *st, const double *G, const double *h, int k, int hard, const double lo[2],
                       const double hi[2], const double aim_in[2], double weight, const double brake[2], double best[2],
                       double *violation, double *scratch) {
    double *g0 = scratch, *g1 = scratch + (k + 4), *hh = scratch + 2 * (k + 4); /* 3 (k + 4) doubles */
    double kw = weight != 1.0 ? sqrt(weight) : 1.0, aim_d = aim_in[0] * kw, aim_a = aim_in[1];
    int n = 0;
    for (int j = 0; j < k; ++j, ++n) {
        g0[n] = weight != 1.0 ? G[2 * j] / kw : G[2 * j];
        g1[n] = G[2 * j + 1];
        hh[n] = h[j];
    }
    const double box[4][3] = {{1.0, 0.0, lo[0] * kw}, {-1.0, 0.0, -hi[0] * kw}, {0.0, 1.0, lo[1]}, {0.0, -1.0, -hi[1]}};
    for (int j = 0; j < 4; ++j, ++n) {
        g0[n] = box[j][0];
        g1[n] = box[j][1];
        hh[n] = box[j][2];
    }
    double best_d = INFINITY;
    int found = 0, blocker = 0;
#define TRY(cx, cy)                                                                                  \
    do {                                                                                             \
        double _x = (cx), _y = (cy), _dd = (_x - aim_d) * (_x - aim_d) + (_y - aim_a) * (_y - aim_a); \
        if (_dd < best_d) {                                                                          \
            if (rows_met(g0, g1, hh, n, _x, _y, &blocker)) {                                         \
                best_d = _dd;                                                                        \
                best[0] = _x;                                                                        \
                best[1] = _y;                                                                        \
                found = 1;                                                                           \
            }                                                                                        \
        }                                                                                            \
    } while (0)
    TRY(aim_d, aim_a);
    /* the projections first: one onto a boundary the aim violates that meets every row is the
     * answer (the feasible set lies on that boundary's side), and no crossing can be nearer */
    int projected = 0;
    for (int a = 0; a < n; ++a) {
        double norm = g0[a] * g0[a] + g1[a] * g1[a], gap = hh[a] - g0[a] * aim_d - g1[a] * aim_a;
        if (norm > 1e-12) {
            int before = found;
            double step = gap / norm, was[2] = {best[0], best[1]};
            TRY(aim_d + step * g0[a], aim_a + step * g1[a]);
            if (gap > 0.0 && (found != before || best[0] != was[0] || best[1] != was[1])) projected = 1;
        }
    }
    for (int a = 0; a < n && !projected; ++a)
        for (int b = a + 1; b < n; ++b) {
            double det = g0[a] * g1[b] - g1[a] * g0[b];
            if (fabs(det) > 1e-12) TRY((hh[a] * g1[b] - g1[a] * hh[b]) / det, (g0[a] * hh[b] - hh[a] * g0[b]) / det);
        }
#undef TRY
    double lo_k[2] = {lo[0] * kw, lo[1]}, hi_k[2] = {hi[0] * kw, hi[1]}, aim_k[2] = {aim_d, aim_a};
    int8_t status = st->SOLVED;
    *violation = 0.0;
    if (!found) {
        double start[2] = {clampd(aim_d, lo_k[0], hi_k[0]), clampd(aim_a, lo_k[1], hi_k[1])};
        double brake_k[2] = {brake ? brake[0] * kw : 0.0, brake ? brake[1] : 0.0};
        status = qp_relaxed(st, g0, g1, hh, k, hard, lo_k, hi_k, aim_k, start, brake ? brake_k : NULL, best,
                            scratch + 3 * (k + 4));
        *violation = rows_violation(g0, g1, hh, k, best[0], best[1]);
    }
    best[0] = clampd(best[0], lo_k[0], hi_k[0]);
    if (weight != 1.0) best[0] = clampd(best[0] / kw, lo[0], hi[0]);
    best[1] = clampd(best[1], lo[1], hi[1]);
    return status;
}

/* ---- ORCA's velocity LP (rlorca.linear_program, RVO2's linearProgram1/2/3) ------------------ */

static double det2(double ax, double ay, double bx, double by) { return ax * by - ay * bx; }

/* lines: k rows of (point x, y, direction x, y) */
static int lp_on_line(const double *lines, int line_no, double radius, const double opt[2], int direction_opt,
                      double result[2]) {
    const double *l = lines + 4 * line_no;
    double px = l[0], py = l[1], dx = l[2], dy = l[3];
    double dot = px * dx + py * dy, disc = dot * dot + radius * radius - (px * px + py * py);
    if (disc < 0.0) return 0;
    double root = sqrt(disc), t_left = -dot - root, t_right = -dot + root;
    for (int i = 0; i < line_no; ++i) {
        const double *q = lines + 4 * i;
        double denom = det2(dx, dy, q[2], q[3]), numer = det2(q[2], q[3], px - q[0], py - q[1]);
        if (fabs(denom) <= LP_EPS) {
            if (numer < 0.0) return 0;
            continue;
        }
        double t = numer / denom;
        if (denom >= 0.0) t_right = fmin(t_right, t);
        else t_left = fmax(t_left, t);
        if (t_left > t_right) return 0;
    }
    double t;
    if (direction_opt) t = opt[0] * dx + opt[1] * dy > 0.0 ? t_right : t_left;
    else t = fmin(fmax(dx * (opt[0] - px) + dy * (opt[1] - py), t_left), t_right);
    result[0] = px + t * dx;
    result[1] = py + t * dy;
    return 1;
}

static int lp_incremental(const double *lines, int k, double radius, const double opt[2], int direction_opt,
                          double result[2]) {
    if (direction_opt) {
        result[0] = opt[0] * radius;
        result[1] = opt[1] * radius;
    } else {
        double norm = hypot(opt[0], opt[1]), scale = norm > radius ? radius / norm : 1.0;
        result[0] = opt[0] * scale;
        result[1] = opt[1] * scale;
    }
    for (int i = 0; i < k; ++i) {
        const double *l = lines + 4 * i;
        if (det2(l[2], l[3], l[0] - result[0], l[1] - result[1]) > 0.0) {
            double saved[2] = {result[0], result[1]};
            if (!lp_on_line(lines, i, radius, opt, direction_opt, result)) {
                result[0] = saved[0];
                result[1] = saved[1];
                return i;
            }
        }
    }
    return k;
}

/* The first `hard` lines (the static obstacles') are kept whole (RVO2's numObstLines). */
static void lp_least_violation(const double *lines, int k, int hard, int begin, double radius, double result[2],
                               double *projected) {
    double distance = 0.0;
    for (int i = begin; i < k; ++i) {
        const double *l = lines + 4 * i;
        double px = l[0], py = l[1], dx = l[2], dy = l[3];
        if (det2(dx, dy, px - result[0], py - result[1]) <= distance) continue;
        memcpy(projected, lines, 4 * (size_t)hard * sizeof(double));
        int n = hard;
        for (int j = hard; j < i; ++j) {
            const double *q = lines + 4 * j;
            double ex = q[2], ey = q[3], determinant = det2(dx, dy, ex, ey), pt_x, pt_y;
            if (fabs(determinant) <= LP_EPS) {
                if (dx * ex + dy * ey > 0.0) continue;
                pt_x = 0.5 * (px + q[0]);
                pt_y = 0.5 * (py + q[1]);
            } else {
                double t = det2(ex, ey, px - q[0], py - q[1]) / determinant;
                pt_x = px + t * dx;
                pt_y = py + t * dy;
            }
            double bx = ex - dx, by = ey - dy, norm = hypot(bx, by);
            projected[4 * n] = pt_x;
            projected[4 * n + 1] = pt_y;
            projected[4 * n + 2] = bx / norm;
            projected[4 * n + 3] = by / norm;
            ++n;
        }
        double saved[2] = {result[0], result[1]}, opt[2] = {-dy, dx};
        if (lp_incremental(projected, n, radius, opt, 1, result) < n) {
            result[0] = saved[0];
            result[1] = saved[1];
        }
        distance = det2(dx, dy, px - result[0], py - result[1]);
    }
}

/* rlorca.linear_program.solve_velocity: returns 1 when feasible; `projected` scratch for 4 k doubles */
static int solve_velocity(const double *lines, int k, int hard, const double preferred[2], double max_speed,
                          double result[2], double *projected) {
    int failed = lp_incremental(lines, k, max_speed, preferred, 0, result);
    if (failed == k) return 1;
    lp_least_violation(lines, k, hard, failed, max_speed, result, projected);
    return 0;
}

/* ---- neighbour selection (rlorca.neighbours) ------------------------------------------------ */

typedef struct {
    double d;
    int64_t i;
} Near;

/* (d, i) comes before near: nearer, or as near and a lower index (a total order) */
#define BEFORE(dist, index, near) ((dist) < (near).d || ((dist) == (near).d && (index) < (near).i))

typedef struct {
    int64_t key, index;
} Cell;

static int cell_cmp(const void *x, const void *y) {
    const Cell *a = x, *b = y;
    if (a->key != b->key) return a->key < b->key ? -1 : 1;
    return a->index < b->index ? -1 : (a->index > b->index);
}

/* The others, and (when there are many) a grid over them of cells a little wider than
 * range / GRID_REACH, so the block of 2 GRID_REACH + 1 cells a side round an agent holds
 * everyone in range. */
typedef struct {
    const double *pos, *vel, *radius;
    Py_ssize_t m;
    Cell *cells;        /* sorted by key; NULL: search them all */
    double *cell_pos;   /* the positions in the order of cells (x, y): read in a row, not by index */
    Py_ssize_t *starts; /* where each key's run begins in cells (n_keys + 1); NULL: search for it */
    double cell, x0, y0;
    int64_t width, n_keys, reach;
} Others;

#define GRID_FROM 32 /* others below which a brute-force search is as fast */

/* The grid for a search within `range`, `reach` cells each side of an agent's own. */
static int grid_build(Others *o, double range, int64_t reach) {
    o->cells = NULL;
    o->cell_pos = NULL;
    o->starts = NULL;
    if (o->m < GRID_FROM) return 0;
    o->reach = reach;
    o->cell = range / (double)reach * (1.0 + 1e-9); /* rounding in floor() never skips a cell */
    double x0 = INFINITY, y0 = INFINITY, x1 = -INFINITY, y1 = -INFINITY;
    for (Py_ssize_t j = 0; j < o->m; ++j) {
        x0 = fmin(x0, o->pos[2 * j]);
        y0 = fmin(y0, o->pos[2 * j + 1]);
        x1 = fmax(x1, o->pos[2 * j]);
        y1 = fmax(y1, o->pos[2 * j + 1]);
    }
    if (!(isfinite(x0) && isfinite(y0) && isfinite(x1) && isfinite(y1))) return 0; /* brute force copes */
    double margin = (double)(2 * reach + 1);
    double span_x = (x1 - x0) / o->cell + margin, span_y = (y1 - y0) / o->cell + margin;
    if (span_x * span_y > 4e18) return 0;
    o->x0 = x0 - (double)reach * o->cell;
    o->y0 = y0 - (double)reach * o->cell;
    o->width = (int64_t)span_y + 1;
    o->n_keys = ((int64_t)span_x + 1) * o->width;
    Cell *keyed = PyMem_Malloc(o->m * sizeof(Cell));
    o->cell_pos = PyMem_Malloc(2 * o->m * sizeof(double));
    if (!keyed || !o->cell_pos) {
        PyMem_Free(keyed);
        return -1;
    }
    for (Py_ssize_t j = 0; j < o->m; ++j) {
        int64_t cx = (int64_t)floor((o->pos[2 * j] - o->x0) / o->cell);
        int64_t cy = (int64_t)floor((o->pos[2 * j + 1] - o->y0) / o->cell);
        keyed[j].key = cx * o->width + cy;
        keyed[j].index = j;
    }
    if (o->n_keys > 8 * (int64_t)o->m + 64) { /* sparse: sort, and search each run */
        qsort(keyed, o->m, sizeof(Cell), cell_cmp);
        o->cells = keyed;
    } else {
        /* dense enough: a counting sort (by key, then by index, as cell_cmp orders) and a
         * table of where each key's run starts */
        o->starts = PyMem_Calloc((size_t)o->n_keys + 1, sizeof(Py_ssize_t));
        o->cells = PyMem_Malloc(o->m * sizeof(Cell));
        Py_ssize_t *fill = PyMem_Malloc(((size_t)o->n_keys + 1) * sizeof(Py_ssize_t));
        if (!o->starts || !o->cells || !fill) {
            PyMem_Free(fill);
            PyMem_Free(keyed);
            return -1;
        }
        for (Py_ssize_t j = 0; j < o->m; ++j) ++o->starts[keyed[j].key + 1];
        for (int64_t c = 0; c < o->n_keys; ++c) o->starts[c + 1] += o->starts[c];
        memcpy(fill, o->starts, (size_t)o->n_keys * sizeof(Py_ssize_t));
        for (Py_ssize_t j = 0; j < o->m; ++j) o->cells[fill[keyed[j].key]++] = keyed[j];
        PyMem_Free(fill);
        PyMem_Free(keyed);
    }
    for (Py_ssize_t e = 0; e < o->m; ++e) {
        o->cell_pos[2 * e] = o->pos[2 * o->cells[e].index];
        o->cell_pos[2 * e + 1] = o->pos[2 * o->cells[e].index + 1];
    }
    return 0;
}

static void grid_free(Others *o) {
    PyMem_Free(o->cells);
    PyMem_Free(o->cell_pos);
    PyMem_Free(o->starts);
    o->cells = NULL;
    o->cell_pos = NULL;
    o->starts = NULL;
}

/* The entries [*from, *to) of cells whose keys lie in [first, last] (one column's cells) */
static void grid_run(const Others *o, int64_t first, int64_t last, Py_ssize_t *from, Py_ssize_t *to) {
    if (o->starts) {
        first = first < 0 ? 0 : first;
        last = last >= o->n_keys ? o->n_keys - 1 : last;
        *from = *to = 0;
        if (first <= last) {
            *from = o->starts[first];
            *to = o->starts[last + 1];
        }
        return;
    }
    Py_ssize_t lo = 0, hi = o->m; /* the first entry of the run */
    while (lo < hi) {
        Py_ssize_t mid = (lo + hi) / 2;
        if (o->cells[mid].key < first) lo = mid + 1;
        else hi = mid;
    }
    *from = lo;
    while (lo < o->m && o->cells[lo].key <= last) ++lo;
    *to = lo;
}

/* The block of cells round (x, y): column c (0 .. 2 reach) is the run of entries
 * [from[c], to[c]) of cells (each column's cells are one run of keys). Returns the columns. */
static int grid_block(const Others *o, double x, double y, Py_ssize_t *from, Py_ssize_t *to) {
    int64_t cx = (int64_t)floor((x - o->x0) / o->cell), cy = (int64_t)floor((y - o->y0) / o->cell);
    int columns = 0;
    for (int64_t ox = -o->reach; ox <= o->reach; ++ox, ++columns) {
        int64_t first = (cx + ox) * o->width + cy - o->reach;
        grid_run(o, first, first + 2 * o->reach, &from[columns], &to[columns]);
    }
    return columns;
}

#define MAX_REACH 2 /* GRID_REACH and close_pairs' reach at most this */
#define GRID_REACH 2 /* cells a side of the agent's own that the neighbour search looks in */

/* The others within range of an agent: squared distance d[c] and index i[c] (room for all) */
typedef struct {
    double *d;
    int64_t *i;
} Candidates;

/* Takes candidate (d, j) into the k nearest so far, near[0 .. *k) in order (at most k_max) */
static inline void take_nearest(Near *near, int *k, int k_max, double d, int64_t j) {
    int at = *k;
    if (at == k_max) {
        if (!BEFORE(d, j, near[k_max - 1])) return;
        --at;
    } else {
        ++*k;
    }
    while (at > 0 && BEFORE(d, j, near[at - 1])) {
        near[at] = near[at - 1];
        --at;
    }
    near[at].d = d;
    near[at].i = j;
}

/* rlorca.neighbours.nearest_within: the at most k_max others strictly within range, nearest
 * first, ties by index, `skip` (the agent itself among the others, or -1) left out. Those in
 * range are gathered first, without a branch (whether one is in range is a coin toss to the
 * branch predictor), then inserted into the k nearest so far: the k first in the total order
 * of (d, index), the same whatever order the others are looked at in. */
static int select_neighbours(double sensing_range, const Others *o, double x, double y, int64_t skip, int k_max,
                             const Candidates *cand, int64_t *chosen) {
    double limit = sensing_range * sensing_range, *cd = cand->d;
    int64_t *ci = cand->i;
    Py_ssize_t c = 0;
    if (o->cells == NULL || !isfinite(x) || !isfinite(y)) {
        for (Py_ssize_t j = 0; j < o->m; ++j) {
            double dx = o->pos[2 * j] - x, dy = o->pos[2 * j + 1] - y, d = dx * dx + dy * dy;
            cd[c] = d;
            ci[c] = j;
            c += (d < limit) & (j != skip);
        }
    } else {
        Py_ssize_t from[2 * MAX_REACH + 1], to[2 * MAX_REACH + 1];
        int columns = grid_block(o, x, y, from, to);
        for (int col = 0; col < columns; ++col)
            for (Py_ssize_t e = from[col]; e < to[col]; ++e) {
                double dx = o->cell_pos[2 * e] - x, dy = o->cell_pos[2 * e + 1] - y, d = dx * dx + dy * dy;
                int64_t j = o->cells[e].index;
                cd[c] = d;
                ci[c] = j;
                c += (d < limit) & (j != skip);
            }
    }
    int k = c < k_max ? (int)c : k_max, taken = 0;
    Near near[MAX_K];
    for (Py_ssize_t a = 0; a < c; ++a) take_nearest(near, &taken, k_max, cd[a], ci[a]);
    for (int j = 0; j < k; ++j) chosen[j] = near[j].i;
    return k;
}

/* ---- one agent's decision: the steps of rlorca.decision.decide_batch ----------------------- */

/* Scratch memory of one decision: the obstacle edges in range, the LP's projected lines and the
 * QP's candidates, for L line slots. */
typedef struct {
    EdgeNear *edges; /* V */
    double *projected; /* 4 L */
    double *qp; /* qp_scratch_size(L) */
} Scratch;

/* rlorca.decision.stopping_path_blocked, for one agent at `state` (disc `radius`) under the
 * physical `action`, among its k neighbours (positions nbr_p, velocities nbr_v, discs nbr_r):
 * whether, for one of them ahead on its line of travel, its stopping path (the step at the
 * action's mean velocity, then braking at max_accel from the most the speed can be at the
 * step's end) and the farthest the neighbour could come along that line (a step at max_accel
 * towards the agent from its present speed along it, then braking) do not both fit in the
 * free way between the discs grown by the safety margin */
static int stopping_path_blocked(const Params *p, const Model *m, const double *state, const double action[2],
                                 const double *nbr_p, const double *nbr_v, const double *nbr_r, int k,
                                 double radius) {
    double a[4], b[2];
    m->velocity_jacobian(p, state, action, a, b);
    double wx = a[0] * action[0] + a[1] * action[1] + b[0];
    double wy = a[2] * action[0] + a[3] * action[1] + b[1];
    double speed = sqrt(wx * wx + wy * wy);
    if (!(speed > 1e-12)) return 0;
    double ux = wx / speed, uy = wy / speed;
    double decel = p->max_accel, dt = p->dt, top = speed + 0.5 * decel * dt;
    double path = speed * dt + top * top / (2.0 * decel);
    for (int j = 0; j < k; ++j) {
        double dx = nbr_p[2 * j] - state[0], dy = nbr_p[2 * j + 1] - state[1];
        double along = dx * ux + dy * uy;
        double lateral_sq = dx * dx + dy * dy - along * along;
        double reach = radius + nbr_r[j] + p->safety_margin;
        if (!(along > 0.0) || !(lateral_sq < reach * reach)) continue;
        double free = fmax(along - sqrt(fmax(reach * reach - lateral_sq, 0.0)), 0.0);
        double c = -(nbr_v[2 * j] * ux + nbr_v[2 * j + 1] * uy), c1 = c + decel * dt; /* towards the agent */
        double theirs = c * dt + 0.5 * decel * dt * dt + c1 * fabs(c1) / (2.0 * decel);
        if (path + theirs > free) return 1;
    }
    return 0;
}

/* DecisionParams.stopping_guard, as rlorca.decision.stopping_guard_actions: where the physical
 * `action` (the filter's normalised `u` times `scale`) is blocked, the brake (the park brake at
 * max_accel, normalised as rlorca.decision.brake_action), or with DecisionParams.stopping_blend
 * the action the largest fraction t of the way to u that passes the rule from the brake's
 * acceleration under u's own turning command (DecisionParams.stopping_keep_turning, but not with
 * no_worse_than_braking), or from the brake itself where that is blocked too, t from
 * STOPPING_BLEND_STEPS halvings of [0, 1]; `u` NULL (an arrived agent's park brake): the brake */
#define STOPPING_BLEND_STEPS 8
static void stopping_guard(const Params *p, const Model *m, const double *state, const double *nbr_p,
                           const double *nbr_v, const double *nbr_r, int k, double radius, const double lo[2],
                           const double hi[2], const double scale[2], const double u[2], double action[2]) {
    if (p->stopping_guard == 0.0 || !stopping_path_blocked(p, m, state, action, nbr_p, nbr_v, nbr_r, k, radius))
        return;
    double base[2];
    m->park(p, state, p->max_accel, lo, hi, base);
    base[0] /= scale[0];
    base[1] /= scale[1];
    double t_lo = 0.0, t_hi = 1.0;
    if (p->stopping_blend != 0.0 && u != NULL) {
        double turning[2] = {u[0] * scale[0], base[1] * scale[1]};
        if (p->stopping_keep_turning != 0.0 && p->no_worse_than_braking == 0.0
            && !stopping_path_blocked(p, m, state, turning, nbr_p, nbr_v, nbr_r, k, radius))
            base[0] = u[0];
        double step[2] = {u[0] - base[0], u[1] - base[1]};
        for (int it = 0; it < STOPPING_BLEND_STEPS; ++it) {
            double mid = 0.5 * (t_lo + t_hi);
            double trial[2] = {(base[0] + mid * step[0]) * scale[0], (base[1] + mid * step[1]) * scale[1]};
            if (stopping_path_blocked(p, m, state, trial, nbr_p, nbr_v, nbr_r, k, radius))
                t_hi = mid;
            else
                t_lo = mid;
        }
        action[0] = (base[0] + t_lo * step[0]) * scale[0];
        action[1] = (base[1] + t_lo * step[1]) * scale[1];
        return;
    }
    action[0] = base[0] * scale[0];
    action[1] = base[1] * scale[1];
}

static void decide_agent(const Params *p, const Statuses *st, const Model *m, const Policy *pol, int method,
                         const Inputs *in, Py_ssize_t i, const Others *others, int k_max, const Candidates *cand,
                         const ObstacleMap *om, int slots, const Scratch *scratch, const Outputs *out) {
    int64_t skip = in->skip[i];
    const double *state = in->states + m->state_size * i, *vel = in->velocities + 2 * i, *goal = in->goals + 2 * i;
    int arrived = in->arrived[i] != 0;
    int backing = in->backing[i] != 0 && !arrived && method == METHOD_RL_ORCA;
    double *action = out->actions + 2 * i, *combined = out->combined + 2 * i, *aim = out->aim + 2 * i;
    double *lo = out->lo + 2 * i, *hi = out->hi + 2 * i;
    int64_t *chosen = out->neighbours + (Py_ssize_t)k_max * i;
    double *lines = out->lines + 4 * (Py_ssize_t)slots * i, *G = out->rows + 2 * (Py_ssize_t)slots * i;
    double *h = out->rhs + (Py_ssize_t)slots * i;
    double scale[2], nbr_p[2 * MAX_K], nbr_v[2 * MAX_K], nbr_r[MAX_K];
    m->action_scale(p, scale);
    out->backed[i] = (uint8_t)backing;
    out->violation[i] = 0.0;
    out->weight[i] = 1.0;
    aim[0] = aim[1] = 0.0;

    /* 1. the K nearest neighbours in range */
    int k = select_neighbours(p->sensing_range, others, state[0], state[1], skip, k_max, cand, chosen);
    out->count[i] = k;
    out->obstacle_count[i] = 0;
    for (int j = k; j < k_max; ++j) chosen[j] = -1;
    for (int j = 0; j < k; ++j) {
        nbr_p[2 * j] = others->pos[2 * chosen[j]];
        nbr_p[2 * j + 1] = others->pos[2 * chosen[j] + 1];
        nbr_v[2 * j] = others->vel[2 * chosen[j]];
        nbr_v[2 * j + 1] = others->vel[2 * chosen[j] + 1];
        nbr_r[j] = others->radius[chosen[j]];
    }

    /* 2. the action box: forward only (reverse while backing off), slower near the goal */
    double goal_dist = sqrt((goal[0] - state[0]) * (goal[0] - state[0]) + (goal[1] - state[1]) * (goal[1] - state[1]));
    double top = p->max_speed;
    if (!arrived && p->approach_decel > 0.0) top = fmin(p->max_speed, sqrt(2.0 * p->approach_decel * goal_dist));
    double floor_speed = backing ? -fmin(p->reverse_speed, -p->min_speed) : 0.0;
    m->action_box(p, state, floor_speed, top, lo, hi);

    /* 3. ORCA half-planes in velocity space: the static obstacles' first (3b,
     * rlorca/_obstacles.h), then one per neighbour */
    int with_lines = method != METHOD_RL;
    /* combined radius r_i + r_j, each enlarged by the margin; each side takes its share */
    double radius = in->radius[i] + p->safety_margin, standing_sq = p->standing_speed * p->standing_speed;
    memset(lines, 0, 4 * (size_t)slots * sizeof(double));
    memset(G, 0, 2 * (size_t)slots * sizeof(double));
    memset(h, 0, (size_t)slots * sizeof(double));
    int obst = 0;
    if (with_lines && om->count > 0)
        obst = obstacle_lines(om, state[0], state[1], vel[0], vel[1], radius, p->time_horizon_obst,
                              p->time_horizon_obst * p->max_speed + radius, p->obstacle_push, scratch->edges, lines);
    out->obstacle_count[i] = obst;
    out->count[i] = obst + k;
    if (with_lines) {
        for (int j = 0; j < k; ++j) {
            double qvx = nbr_v[2 * j], qvy = nbr_v[2 * j + 1];
            int standing = qvx * qvx + qvy * qvy < standing_sq;
            orca_line(state[0], state[1], vel[0], vel[1], radius + (nbr_r[j] + p->safety_margin), nbr_p[2 * j],
                      nbr_p[2 * j + 1], qvx, qvy,
                      standing ? p->standing_time_horizon : p->time_horizon, p->dt,
                      standing ? p->standing_responsibility : 0.5, lines + 4 * (obst + j));
        }
    }
    int total = obst + k; /* the lines: obstacles' then neighbours' */

    /* 4. an arrived agent parks; rl-orca's park brake is guarded like any action (at max_accel
     * where the soft stop at park_decel would not fit in the free way ahead) */
    if (arrived) {
        m->park(p, state, p->park_decel, lo, hi, action);
        combined[0] = action[0];
        combined[1] = action[1];
        if (method == METHOD_RL_ORCA)
            stopping_guard(p, m, state, nbr_p, nbr_v, nbr_r, k, in->radius[i], lo, hi, scale, NULL, action);
        out->status[i] = st->ARRIVED;
        return;
    }

    /* orca: ORCA's LP on the preferred velocity, then the tracking controller */
    if (method == METHOD_ORCA) {
        double dx = goal[0] - state[0], dy = goal[1] - state[1], dist = hypot(dx, dy);
        double pref_speed = fmin(p->max_speed, p->goal_gain * dist);
        double kk = pref_speed / fmax(dist, 1e-12);
        double preferred[2] = {dx * kk, dy * kk}, velocity[2] = {preferred[0], preferred[1]};
        out->status[i] = st->FREE;
        int violated = 0;
        for (int j = 0; j < total; ++j) {
            const double *l = lines + 4 * j;
            if (det2(l[2], l[3], preferred[0] - l[0], preferred[1] - l[1]) < -FEASIBILITY_TOL) violated = 1;
        }
        if (violated) {
            int feasible = solve_velocity(lines, total, obst, preferred, p->max_speed, velocity, scratch->projected);
            out->status[i] = feasible ? st->SOLVED : st->RELAXED;
            double worst = 0.0;
            for (int j = 0; j < total; ++j) {
                const double *l = lines + 4 * j;
                worst = fmax(worst, -det2(l[2], l[3], velocity[0] - l[0], velocity[1] - l[1]));
            }
            out->violation[i] = worst;
        }
        /* the tracking controller runs in Python, the robot model's `track` (numpy's tan and
         * atan differ from libm's in the last bit, and swarm eval has always used numpy's) */
        out->preferred[2 * i] = preferred[0];
        out->preferred[2 * i + 1] = preferred[1];
        out->velocity[2 * i] = velocity[0];
        out->velocity[2 * i + 1] = velocity[1];
        combined[0] = combined[1] = action[0] = action[1] = 0.0;
        return;
    }

    /* 5. the policy over each neighbour, combined (paper eq. (combine)) */
    double u[2];
    policy_action(p, m, pol, state, vel, goal, nbr_p, nbr_v, k, u);
    u[0] = clampd(u[0] + p->nudge * in->nudges[i], -1.0, 1.0); /* rlorca.nudge: break symmetry */
    combined[0] = u[0] * scale[0];
    combined[1] = u[1] * scale[1];

    /* 6. the QP's target: the combined action, or full reverse while backing off
     * (rlorca.recovery.back_off_target) */
    if (backing) {
        double psi = state[m->heading], side = -sin(psi) * (goal[0] - state[0]) + cos(psi) * (goal[1] - state[1]);
        u[0] = side > 0.0 ? -1.0 : 1.0;
        u[1] = -1.0;
    }
    aim[0] = u[0];
    aim[1] = u[1];
    double start[2] = {clampd(u[0], lo[0], hi[0]), clampd(u[1], lo[1], hi[1])};
    action[0] = start[0] * scale[0];
    action[1] = start[1] * scale[1];
    if (method == METHOD_RL) {
        out->status[i] = st->UNFILTERED;
        return;
    }

    /* 7. the half-planes in action space, n.(A u + b) >= n.p, linearised at the start
     * (paper eqs. (linear), (cons)) */
    double a[4], b[2];
    m->velocity_jacobian(p, state, action, a, b);
    double a11 = a[0] * scale[0], a21 = a[2] * scale[0], a12 = a[1] * scale[1], a22 = a[3] * scale[1];
    int unsafe = 0;
    for (int j = 0; j < total; ++j) {
        const double *ln = lines + 4 * j;
        double nx = -ln[3], ny = ln[2];
        G[2 * j] = nx * a11 + ny * a21;
        G[2 * j + 1] = nx * a12 + ny * a22;
        h[j] = nx * (ln[0] - b[0]) + ny * (ln[1] - b[1]); /* this order: the bits swarm eval always had */
        if (G[2 * j] * start[0] + G[2 * j + 1] * start[1] - h[j] < -FEASIBILITY_TOL) unsafe = 1;
    }
    out->status[i] = st->FREE;
    if (!unsafe) {
        stopping_guard(p, m, state, nbr_p, nbr_v, nbr_r, k, in->radius[i], lo, hi, scale, start, action);
        return;
    }

    /* 8. the nearest safe action (paper eq. (mca)), or the least unsafe one */
    double weight = qp_steer_weight(p, state, nbr_p, nbr_v, k, backing), best[2] = {0.0, 0.0};
    out->weight[i] = weight;
    double brake[2]; /* rlorca.decision.brake_action: the park brake at max_accel, normalised */
    m->park(p, state, p->max_accel, lo, hi, brake);
    brake[0] /= scale[0];
    brake[1] /= scale[1];
    /* DecisionParams.no_worse_than_braking: the relaxed QP's floors at the brake action, or none */
    out->status[i] = qp_solve(st, G, h, total, obst, lo, hi, u, weight, p->no_worse_than_braking != 0.0 ? brake : NULL, best,
                              &out->violation[i], scratch->qp);
    action[0] = best[0] * scale[0];
    action[1] = best[1] * scale[1];
    stopping_guard(p, m, state, nbr_p, nbr_v, nbr_r, k, in->radius[i], lo, hi, scale, best, action);
}

/* ---- the Python entry point ------------------------------------------------------------------ */

static int read_params(PyObject *dict, Params *p, Statuses *st, int *method) {
    if (!PyDict_Check(dict)) {
        PyErr_SetString(PyExc_TypeError, "decide: params must be a dict");
        return -1;
    }
    Py_ssize_t known = 0;
    PyObject *v;
#define READ(name)                                                                         \
    v = PyDict_GetItemString(dict, #name);                                                 \
    if (!v) {                                                                              \
        PyErr_SetString(PyExc_KeyError, "decide: params lack '" #name "'");                \
        return -1;                                                                         \
    }                                                                                      \
    p->name = PyFloat_AsDouble(v);                                                         \
    if (p->name == -1.0 && PyErr_Occurred()) return -1;                                    \
    ++known;
    PARAMS(READ)
#undef READ
#define READ_STATUS(name)                                                                  \
    v = PyDict_GetItemString(dict, "status_" #name);                                       \
    if (!v) {                                                                              \
        PyErr_SetString(PyExc_KeyError, "decide: params lack 'status_" #name "'");         \
        return -1;                                                                         \
    }                                                                                      \
    st->name = (int8_t)PyLong_AsLong(v);                                                   \
    if (PyErr_Occurred()) return -1;                                                       \
    ++known;
    STATUSES(READ_STATUS)
#undef READ_STATUS
    if (PyDict_Size(dict) != known) {
        PyErr_SetString(PyExc_KeyError, "decide: params hold a key the kernel does not know (see PARAMS)");
        return -1;
    }
    *method = (int)p->method;
    if (*method < 0 || *method >= METHOD_COUNT || p->max_neighbours < 1 || p->max_neighbours > MAX_K ||
        !(p->model >= 0 && p->model < MODEL_COUNT) || p->model != (int)p->model) {
        PyErr_SetString(PyExc_ValueError, "decide: method, model or max_neighbours out of range");
        return -1;
    }
    return 0;
}

static int check_buffer(const Py_buffer *b, const char *name, Py_ssize_t itemsize, Py_ssize_t n, Py_ssize_t width) {
    if (b->len != itemsize * n * width) {
        PyErr_Format(PyExc_ValueError, "decide: %s holds %zd bytes, expected %zd", name, b->len, itemsize * n * width);
        return -1;
    }
    return 0;
}

/* The static map of the obst_* buffers (V vertices), checked: -1 with a ValueError if they do
 * not describe one map. */
static int map_of(const Py_buffer *points, const Py_buffer *dirs, const Py_buffer *next, const Py_buffer *prev,
                  const Py_buffer *convex, ObstacleMap *om) {
    *om = (ObstacleMap){points->buf, dirs->buf, next->buf, prev->buf, convex->buf,
                        points->len / (Py_ssize_t)(2 * sizeof(double))};
    if (dirs->len != points->len || next->len != om->count * (Py_ssize_t)sizeof(int64_t) || prev->len != next->len ||
        convex->len != om->count) {
        PyErr_SetString(PyExc_ValueError, "decide: the obst_* buffers do not describe one map of V vertices");
        return -1;
    }
    for (Py_ssize_t v = 0; v < om->count; ++v)
        if (om->next[v] < 0 || om->next[v] >= om->count || om->prev[v] < 0 || om->prev[v] >= om->count) {
            PyErr_SetString(PyExc_ValueError, "decide: obst_next or obst_prev points outside the map");
            return -1;
        }
    return 0;
}

/* The policy of the buffers (widths, theta, inv_scale) of rlorca.policy.Policy, checked: -1 with
 * a ValueError if they do not describe an 8-...-2 MLP. */
static int policy_of(const Py_buffer *widths, const Py_buffer *theta, const Py_buffer *inv, Policy *pol) {
    pol->widths = widths->buf;
    pol->layers = widths->len / (Py_ssize_t)sizeof(int64_t) - 1;
    pol->theta = theta->buf;
    pol->inv_scale = inv->buf;
    Py_ssize_t n_theta = 0;
    for (Py_ssize_t l = 0; l < pol->layers; ++l) {
        if (pol->widths[l] < 1 || pol->widths[l] > MAX_WIDTH || pol->widths[l + 1] < 1 || pol->widths[l + 1] > MAX_WIDTH) {
            PyErr_SetString(PyExc_ValueError, "decide: policy layer width out of range");
            return -1;
        }
        n_theta += (pol->widths[l] + 1) * pol->widths[l + 1];
    }
    if (pol->layers < 1 || pol->widths[0] != 8 || pol->widths[pol->layers] != 2 ||
        theta->len != n_theta * (Py_ssize_t)sizeof(double) || inv->len != 8 * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "decide: the policy's buffers do not describe an 8-...-2 MLP");
        return -1;
    }
    return 0;
}

static PyObject *decide(PyObject *self, PyObject *args, PyObject *kwargs) {
    static char *kwlist[] = {"params", "policy", "others_pos", "others_vel", "others_radius", "obst_points",
                             "obst_dirs", "obst_next", "obst_prev", "obst_convex",
#define AS_NAME(name, ctype, code, fixed, per_k, per_line) #name,
                             INPUTS(AS_NAME) OUTPUTS(AS_NAME)
#undef AS_NAME
                             NULL};
    PyObject *params_dict, *policy_obj;
    Py_buffer b_opos, b_ovel, b_orad, b_opts, b_odirs, b_onext, b_oprev, b_oconvex;
#define AS_BUFFER(name, ctype, code, fixed, per_k, per_line) Py_buffer b_##name;
    INPUTS(AS_BUFFER)
    OUTPUTS(AS_BUFFER)
#undef AS_BUFFER
    if (!PyArg_ParseTupleAndKeywords(args, kwargs,
                                     "OOy*y*y*y*y*y*y*y*"
#define AS_IN_FMT(name, ctype, code, fixed, per_k, per_line) "y*"
                                     INPUTS(AS_IN_FMT)
#undef AS_IN_FMT
#define AS_OUT_FMT(name, ctype, code, fixed, per_k, per_line) "w*"
                                     OUTPUTS(AS_OUT_FMT)
#undef AS_OUT_FMT
                                     ":decide",
                                     kwlist, &params_dict, &policy_obj, &b_opos, &b_ovel, &b_orad, &b_opts,
                                     &b_odirs, &b_onext, &b_oprev, &b_oconvex
#define AS_ADDR(name, ctype, code, fixed, per_k, per_line) , &b_##name
                                     INPUTS(AS_ADDR) OUTPUTS(AS_ADDR)
#undef AS_ADDR
                                     ))
        return NULL;
    PyObject *result = NULL;
    Py_buffer b_widths = {0}, b_theta = {0}, b_inv = {0};
    int have_policy = 0;
    Candidates cand = {NULL, NULL};
    Others others = {0};
    Scratch scratch = {0};
    Params p;
    Statuses st;
    int method;
    if (read_params(params_dict, &p, &st, &method) < 0) goto done;
    int k_max = (int)p.max_neighbours;
    const Model *model = MODEL_TABLE[(int)p.model];
    Py_ssize_t n = b_states.len / (Py_ssize_t)(model->state_size * sizeof(double));
    others.pos = b_opos.buf;
    others.vel = b_ovel.buf;
    others.radius = b_orad.buf;
    others.m = b_opos.len / (Py_ssize_t)(2 * sizeof(double));
    if (b_ovel.len != b_opos.len || b_orad.len != others.m * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "decide: others_pos, others_vel and others_radius differ in length");
        goto done;
    }
    ObstacleMap om;
    if (map_of(&b_opts, &b_odirs, &b_onext, &b_oprev, &b_oconvex, &om) < 0) goto done;
    int slots = k_max + (int)om.count;
#define CHECK(name, ctype, code, fixed, per_k, per_line) \
    if (check_buffer(&b_##name, #name, sizeof(ctype), n, (fixed) + (per_k) * k_max + (per_line) * slots) < 0) goto done;
    INPUTS(CHECK)
    OUTPUTS(CHECK)
#undef CHECK
    Policy pol = {0};
    if (method != METHOD_ORCA) {
        if (!PyArg_ParseTuple(policy_obj, "y*y*y*", &b_widths, &b_theta, &b_inv)) goto done;
        have_policy = 1;
        if (policy_of(&b_widths, &b_theta, &b_inv, &pol) < 0) goto done;
    }
    Inputs in;
    Outputs out;
#define TAKE(name, ctype, code, fixed, per_k, per_line) in.name = b_##name.buf;
    INPUTS(TAKE)
#undef TAKE
    for (Py_ssize_t i = 0; i < n; ++i) {
        if (in.skip[i] < -1 || in.skip[i] >= others.m) {
            PyErr_SetString(PyExc_ValueError, "decide: skip holds an index outside the others");
            goto done;
        }
    }
#define TAKE(name, ctype, code, fixed, per_k, per_line) out.name = b_##name.buf;
    OUTPUTS(TAKE)
#undef TAKE
    cand.d = PyMem_Malloc((others.m > 0 ? others.m : 1) * sizeof(double));
    cand.i = PyMem_Malloc((others.m > 0 ? others.m : 1) * sizeof(int64_t));
    scratch.edges = PyMem_Malloc((om.count > 0 ? om.count : 1) * sizeof(EdgeNear));
    scratch.projected = PyMem_Malloc(4 * (size_t)slots * sizeof(double));
    scratch.qp = PyMem_Malloc(qp_scratch_size((size_t)slots) * sizeof(double));
    if (!cand.d || !cand.i || !scratch.edges || !scratch.projected || !scratch.qp || grid_build(&others, p.sensing_range, GRID_REACH) < 0) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; ++i)
        decide_agent(&p, &st, model, &pol, method, &in, i, &others, k_max, &cand, &om, slots, &scratch, &out);
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    PyMem_Free(cand.d);
    PyMem_Free(cand.i);
    PyMem_Free(scratch.edges);
    PyMem_Free(scratch.projected);
    PyMem_Free(scratch.qp);
    grid_free(&others);
    if (have_policy) {
        PyBuffer_Release(&b_widths);
        PyBuffer_Release(&b_theta);
        PyBuffer_Release(&b_inv);
    }
    PyBuffer_Release(&b_opos);
    PyBuffer_Release(&b_ovel);
    PyBuffer_Release(&b_orad);
    PyBuffer_Release(&b_opts);
    PyBuffer_Release(&b_odirs);
    PyBuffer_Release(&b_onext);
    PyBuffer_Release(&b_oprev);
    PyBuffer_Release(&b_oconvex);
#define RELEASE(name, ctype, code, fixed, per_k, per_line) PyBuffer_Release(&b_##name);
    INPUTS(RELEASE)
    OUTPUTS(RELEASE)
#undef RELEASE
    return result;
}

/* rlorca.neighbours.neighbour_table: for each of the M positions[M * 2], the indices of its at
 * most k nearest others strictly within sensing_range, nearest first, ties by index, written
 * to table[M * k] with -1 in the slots left over: the neighbours decide() chooses. */
static PyObject *neighbour_table(PyObject *self, PyObject *args, PyObject *kwargs) {
    static char *kwlist[] = {"positions", "k", "sensing_range", "table", NULL};
    Py_buffer b_pos, b_table;
    int k;
    double sensing_range;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "y*idw*:neighbour_table", kwlist, &b_pos, &k, &sensing_range,
                                     &b_table))
        return NULL;
    PyObject *result = NULL;
    Others o = {0};
    Candidates cand = {NULL, NULL};
    o.pos = b_pos.buf;
    o.m = b_pos.len / (Py_ssize_t)(2 * sizeof(double));
    if (k < 1 || k > MAX_K || !(sensing_range > 0.0) || b_pos.len != o.m * (Py_ssize_t)(2 * sizeof(double)) ||
        b_table.len != o.m * k * (Py_ssize_t)sizeof(int64_t)) {
        PyErr_SetString(PyExc_ValueError, "neighbour_table: k out of [1, 256], sensing_range not positive, or "
                                          "table not M x k int64 for M positions");
        goto done;
    }
    cand.d = PyMem_Malloc((o.m > 0 ? o.m : 1) * sizeof(double));
    cand.i = PyMem_Malloc((o.m > 0 ? o.m : 1) * sizeof(int64_t));
    if (!cand.d || !cand.i || grid_build(&o, sensing_range, GRID_REACH) < 0) {
        PyErr_NoMemory();
        goto done;
    }
    int64_t *table = b_table.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t a = 0; a < o.m; ++a) {
        int64_t *row = table + (Py_ssize_t)k * a;
        int found = select_neighbours(sensing_range, &o, o.pos[2 * a], o.pos[2 * a + 1], a, k, &cand, row);
        for (int j = found; j < k; ++j) row[j] = -1;
    }
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    PyMem_Free(cand.d);
    PyMem_Free(cand.i);
    grid_free(&o);
    PyBuffer_Release(&b_pos);
    PyBuffer_Release(&b_table);
    return result;
}

/* rlorca.neighbours.close_pairs: every pair i < j of positions[M * 2] strictly closer than
 * cutoff, written to i_out, j_out, d_out (capacity c each, in no particular order); returns
 * how many there are (more than c: call again with room for them). */
static PyObject *close_pairs(PyObject *self, PyObject *args, PyObject *kwargs) {
    static char *kwlist[] = {"positions", "cutoff", "i_out", "j_out", "d_out", NULL};
    Py_buffer b_pos, b_i, b_j, b_d;
    double cutoff;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "y*dw*w*w*:close_pairs", kwlist, &b_pos, &cutoff, &b_i, &b_j,
                                     &b_d))
        return NULL;
    PyObject *result = NULL;
    Others o = {0};
    o.pos = b_pos.buf;
    o.m = b_pos.len / (Py_ssize_t)(2 * sizeof(double));
    Py_ssize_t cap = b_i.len / (Py_ssize_t)sizeof(int64_t), count = 0;
    if (b_j.len != b_i.len || b_d.len != cap * (Py_ssize_t)sizeof(double) || !(cutoff > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "close_pairs: output buffers differ in size, or cutoff is not positive");
        goto done;
    }
    if (grid_build(&o, cutoff, 1) < 0) {
        PyErr_NoMemory();
        goto done;
    }
    int64_t *io = b_i.buf, *jo = b_j.buf;
    double *dout = b_d.buf, limit = cutoff * cutoff;
    const double *pos = o.pos;
    Py_BEGIN_ALLOW_THREADS
    /* others a and b at (x, y) and (bx, by): a pair when strictly closer than the cutoff */
#define PAIR(a, b, x, y, bx, by)                                                           \
    do {                                                                               \
        double dx = (x) - (bx), dy = (y) - (by), dd = dx * dx + dy * dy;               \
        if (dd <= limit * (1.0 + 1e-9) && sqrt(dd) < cutoff) {                         \
            if (count < cap) {                                                         \
                io[count] = (a) < (b) ? (a) : (b);                                     \
                jo[count] = (a) < (b) ? (b) : (a);                                     \
                dout[count] = sqrt(dd);                                                \
            }                                                                          \
            ++count;                                                                   \
        }                                                                              \
    } while (0)
    if (o.starts) {
        /* cell by cell, each pair once: with the later ones of the same cell, then with the
         * cell above and the three of the next column (the forward half of the 3 x 3 block) */
        for (int64_t key = 0; key < o.n_keys; ++key)
            for (Py_ssize_t e = o.starts[key]; e < o.starts[key + 1]; ++e) {
                int64_t a = o.cells[e].index;
                double x = o.cell_pos[2 * e], y = o.cell_pos[2 * e + 1];
                Py_ssize_t from[2], to[2];
                grid_run(&o, key, key + 1, &from[0], &to[0]);
                grid_run(&o, key + o.width - 1, key + o.width + 1, &from[1], &to[1]);
                from[0] = e + 1;
                for (int run = 0; run < 2; ++run)
                    for (Py_ssize_t f = from[run]; f < to[run]; ++f)
                        PAIR(a, o.cells[f].index, x, y, o.cell_pos[2 * f], o.cell_pos[2 * f + 1]);
            }
    } else {
        for (Py_ssize_t a = 0; a < o.m; ++a) {
            double x = pos[2 * a], y = pos[2 * a + 1];
            if (o.cells == NULL || !isfinite(x) || !isfinite(y)) {
                for (Py_ssize_t b = a + 1; b < o.m; ++b) PAIR(a, b, x, y, pos[2 * b], pos[2 * b + 1]);
                continue;
            }
            Py_ssize_t from[2 * MAX_REACH + 1], to[2 * MAX_REACH + 1];
            int columns = grid_block(&o, x, y, from, to);
            for (int c = 0; c < columns; ++c)
                for (Py_ssize_t e = from[c]; e < to[c]; ++e)
                    if (o.cells[e].index > a) PAIR(a, o.cells[e].index, x, y, o.cell_pos[2 * e], o.cell_pos[2 * e + 1]);
        }
    }
#undef PAIR
    Py_END_ALLOW_THREADS
    result = PyLong_FromSsize_t(count);
done:
    grid_free(&o);
    PyBuffer_Release(&b_pos);
    PyBuffer_Release(&b_i);
    PyBuffer_Release(&b_j);
    PyBuffer_Release(&b_d);
    return result;
}

/* rlorca.obstacles fast paths. edges[E * 4]: each edge of the map (a vertex to the next on its
 * polygon) as ax, ay, bx, by; owner[E]: its polygon (int64, 0 .. P - 1, each polygon's edges
 * together). The same arithmetic as the numpy references (ObstacleMap.segment_clearance and
 * signed_distances), term for term. */
static double seg_point_dist(double px, double py, double ax, double ay, double bx, double by) {
    double ex = bx - ax, ey = by - ay, rx = px - ax, ry = py - ay;
    double t = (rx * ex + ry * ey) / (ex * ex + ey * ey);
    t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    double gx = rx - t * ex, gy = ry - t * ey;
    return sqrt(gx * gx + gy * gy);
}

/* The smallest distance [m] between the segment p-q and any of the n edges e; 0 when it
 * crosses one (ObstacleMap.segment_clearance_reference). */
static double edges_segment_clearance(const double *e, Py_ssize_t n, double px, double py, double qx, double qy) {
    double dx = qx - px, dy = qy - py, best = INFINITY;
    int crosses = 0, moves = dx != 0.0 || dy != 0.0;
    for (Py_ssize_t k = 0; k < n && !crosses; ++k) {
        double rx = e[4 * k], ry = e[4 * k + 1], sx = e[4 * k + 2], sy = e[4 * k + 3];
        double ex = sx - rx, ey = sy - ry, cross = dx * ey - dy * ex, rpx = rx - px, rpy = ry - py;
        if (cross != 0.0) {
            double t = (rpx * ey - rpy * ex) / cross, u = (rpx * dy - rpy * dx) / cross;
            if (t >= 0.0 && t <= 1.0 && u >= 0.0 && u <= 1.0) crosses = 1;
        }
        double d = seg_point_dist(px, py, rx, ry, sx, sy);
        if (d < best) best = d;
        d = seg_point_dist(qx, qy, rx, ry, sx, sy);
        if (d < best) best = d;
        if (moves) {
            d = seg_point_dist(rx, ry, px, py, qx, qy);
            if (d < best) best = d;
            d = seg_point_dist(sx, sy, px, py, qx, qy);
            if (d < best) best = d;
        }
    }
    return crosses ? 0.0 : best;
}

/* The distance [m] from (x, y) to the nearest polygon of the n edges e (owner: each edge's
 * polygon), negative inside one (minus the depth): per polygon, the distance to its boundary
 * with the sign of the crossing-number test; the smallest of them. */
static double edges_signed_distance(const double *e, const int64_t *owner, Py_ssize_t n, double x, double y) {
    double best = INFINITY;
    for (Py_ssize_t k = 0; k < n;) {
        int64_t poly = owner[k];
        double dist = INFINITY;
        int inside = 0;
        for (; k < n && owner[k] == poly; ++k) {
            double ax = e[4 * k], ay = e[4 * k + 1], bx = e[4 * k + 2], by = e[4 * k + 3];
            double d = seg_point_dist(x, y, ax, ay, bx, by);
            if (d < dist) dist = d;
            if ((ay > y) != (by > y) && x < ax + (y - ay) * (bx - ax) / (by - ay)) inside = !inside;
        }
        double signed_d = inside ? -dist : dist;
        if (signed_d < best) best = signed_d;
    }
    return best;
}

/* segment_clearance(edges, px, py, qx, qy) -> the smallest distance [m] between the segment
 * p-q and any edge; 0 when it crosses one. */
static PyObject *segment_clearance(PyObject *self, PyObject *args) {
    Py_buffer b_e;
    double px, py, qx, qy;
    if (!PyArg_ParseTuple(args, "y*dddd:segment_clearance", &b_e, &px, &py, &qx, &qy)) return NULL;
    double best = edges_segment_clearance(b_e.buf, b_e.len / (Py_ssize_t)(4 * sizeof(double)), px, py, qx, qy);
    PyBuffer_Release(&b_e);
    return PyFloat_FromDouble(best);
}

/* signed_distance(edges, owner, x, y) -> the distance [m] from (x, y) to the nearest polygon,
 * negative inside one (edges_signed_distance). */
static PyObject *signed_distance(PyObject *self, PyObject *args) {
    Py_buffer b_e, b_o;
    double x, y;
    if (!PyArg_ParseTuple(args, "y*y*dd:signed_distance", &b_e, &b_o, &x, &y)) return NULL;
    double best = edges_signed_distance(b_e.buf, b_o.buf, b_e.len / (Py_ssize_t)(4 * sizeof(double)), x, y);
    PyBuffer_Release(&b_e);
    PyBuffer_Release(&b_o);
    return PyFloat_FromDouble(best);
}

#include "_routes.h" /* the agents' route step (rlorca.routes.RouteFollower.targets): route_targets */
#include "_detour.h" /* rlorca.detour's search, and its entry point detour_paths */
#include "_one_agent.h" /* one agent's decision with its parameters kept: OneAgent, roll_forward, stale_margins;
                           * its detour (OneDetour) and its nudge (nudge_at) */

static PyMethodDef methods[] = {
    {"decide", (PyCFunction)(void (*)(void))decide, METH_VARARGS | METH_KEYWORDS,
     "decide(params, policy, others_pos, others_vel, others_radius, <INPUTS>, <OUTPUTS>): the decisions of a "
     "batch of agents, written into the OUTPUTS buffers (see rlorca/_kernel.c)."},
    {"neighbour_table", (PyCFunction)(void (*)(void))neighbour_table, METH_VARARGS | METH_KEYWORDS,
     "neighbour_table(positions, k, sensing_range, table): each one's k nearest others in range, -1 past them."},
    {"close_pairs", (PyCFunction)(void (*)(void))close_pairs, METH_VARARGS | METH_KEYWORDS,
     "close_pairs(positions, cutoff, i_out, j_out, d_out) -> count: the pairs closer than cutoff."},
    {"route_targets", route_targets, METH_VARARGS,
     "route_targets(edges, owner, routes, state, positions, goals, out, flags, clearance, lo, hi) -> flagged: "
     "the route step of agents lo .. hi - 1 (rlorca.routes.RouteFollower.targets; see rlorca/_routes.h)."},
    {"segment_clearance", segment_clearance, METH_VARARGS,
     "segment_clearance(edges, px, py, qx, qy) -> the distance from the segment p-q to the obstacle edges."},
    {"signed_distance", signed_distance, METH_VARARGS,
     "signed_distance(edges, owner, x, y) -> the signed distance from (x, y) to the polygons."},
    {"detour_paths", (PyCFunction)(void (*)(void))detour_paths, METH_VARARGS | METH_KEYWORDS,
     "detour_paths(rows, positions, goals, radii, table, walls, safety_margin, ring, cos_side, grow, slack, first, "
     "length, found): the paths round parked agents of rlorca.detour, for a batch of agents."},
    {"detour_crowd", (PyCFunction)(void (*)(void))detour_crowd, METH_VARARGS | METH_KEYWORDS,
     "detour_crowd(positions, goals, radii, active, walls, k, sensing_range, safety_margin, ring, cos_side, grow, "
     "slack, first, length, found): rlorca.detour.detour_goals' paths for a crowd, neighbours chosen here."},
    {"roll_forward", roll_forward_entry, METH_VARARGS,
     "roll_forward(params, state, velocity, pending) -> (state, velocity): the robot stepped over the pending actions."},
    {"nudge_at", (PyCFunction)(void (*)(void))nudge_at_entry, METH_FASTCALL,
     "nudge_at(agent_part, tick) -> float: rlorca.nudge's perturbation of an agent at a tick."},
    {"stale_margins", stale_margins_entry, METH_VARARGS,
     "stale_margins(position, velocity, others_pos, others_vel, age) -> list: rlorca.decision.stale_margins."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "rlorca._kernel", NULL, -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) {
    if (PyType_Ready(&OneAgentType) < 0 || PyType_Ready(&OneDetourType) < 0) return NULL;
    PyObject *mod = PyModule_Create(&module);
    if (!mod) return NULL;
    Py_INCREF(&OneAgentType);
    PyModule_AddObject(mod, "OneAgent", (PyObject *)&OneAgentType);
    Py_INCREF(&OneDetourType);
    PyModule_AddObject(mod, "OneDetour", (PyObject *)&OneDetourType);
#define AS_STR(name) #name,
    const char *params[] = {PARAMS(AS_STR)};
    const char *statuses[] = {STATUSES(AS_STR)};
#undef AS_STR
#define AS_TEXT(name, text) text,
    const char *method_names[] = {METHODS(AS_TEXT)};
    const char *model_names[] = {MODELS(AS_TEXT)};
#undef AS_TEXT
    PyObject *t_params = PyTuple_New(sizeof params / sizeof *params);
    for (size_t j = 0; j < sizeof params / sizeof *params; ++j) PyTuple_SET_ITEM(t_params, j, PyUnicode_FromString(params[j]));
    PyObject *t_status = PyTuple_New(sizeof statuses / sizeof *statuses);
    for (size_t j = 0; j < sizeof statuses / sizeof *statuses; ++j)
        PyTuple_SET_ITEM(t_status, j, PyUnicode_FromString(statuses[j]));
    PyObject *t_methods = PyTuple_New(METHOD_COUNT);
    for (int j = 0; j < METHOD_COUNT; ++j) PyTuple_SET_ITEM(t_methods, j, PyUnicode_FromString(method_names[j]));
    PyObject *t_models = PyTuple_New(MODEL_COUNT);
    for (int j = 0; j < MODEL_COUNT; ++j) PyTuple_SET_ITEM(t_models, j, PyUnicode_FromString(model_names[j]));
    PyObject *t_out = PyList_New(0);
    PyObject *t_in = PyList_New(0);
#define AS_SPEC(name, ctype, code, fixed, per_k, per_line)                          \
    {                                                                     \
        PyObject *spec = Py_BuildValue("(ssiii)", #name, code, fixed, per_k, per_line); \
        PyList_Append(list, spec);                                        \
        Py_XDECREF(spec);                                                 \
    }
    PyObject *list = t_out;
    OUTPUTS(AS_SPEC)
    list = t_in;
    INPUTS(AS_SPEC)
#undef AS_SPEC
    PyModule_AddObject(mod, "PARAMS", t_params);
    PyModule_AddObject(mod, "STATUSES", t_status);
    PyModule_AddObject(mod, "METHODS", t_methods);
    PyModule_AddObject(mod, "MODELS", t_models);
    PyModule_AddObject(mod, "OUTPUTS", PyList_AsTuple(t_out));
    PyModule_AddObject(mod, "INPUTS", PyList_AsTuple(t_in));
    Py_DECREF(t_out);
    Py_DECREF(t_in);
    return mod;
}
