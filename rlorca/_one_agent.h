/* One agent's decision with everything but the tick's own data kept between calls, for
 * rlorca/_kernel.c: the entry of an agent process (rlorca.decision._OneAgent), where decide()
 * would parse its 37 parameters, the policy's weights, the static map and some 30 buffers on
 * every call. OneAgent(...) takes them once; its decide() takes only what changes from tick to
 * tick and runs the same decide_agent as the batch entry, so it gives the same bits
 * (tests/test_kernel.py holds the two equal on random crowds, every method and model).
 *
 * Its decide() can also answer for a view whose data are old (an agent process in realtime,
 * rlorca.decision.decide's `pending` and `age`): the agent's own state rolled forward over
 * the actions it has already sent (the robot model's step, the same arithmetic as the Python
 * floats of rlorca.dynamics' step_one), its neighbours moved on at their velocity and their
 * discs grown by rlorca.decision.stale_margins; the same sums in the same order as those
 * references (no fused multiply-add: the build turns contraction off), bit for bit (a test).
 *
 * Two more pieces of an agent process's tick live here: OneDetour, rlorca.detour.OneDetour's
 * compiled path (its K nearest in a view chosen as the decision chooses them, then the detour
 * search of _detour.h round the walls among them, in one call), and nudge_at, rlorca.nudge's
 * SplitMix64 mixing of a tick (tests/test_agent.py, test_detour.py and test_nudge.py hold each
 * to its Python definition bit for bit).
 */

#ifndef RLORCA_ONE_AGENT_H
#define RLORCA_ONE_AGENT_H

/* ---- the robot models' step, one vehicle (rlorca.dynamics: each model's step_one) ---------- */

/* The distance along a speed ramp from `speed` at `accel` over dt, clipped to [v_min, v_max]
 * (rlorca.dynamics.bicycle._distance_one), and the end speed */
static void ramp_one(double speed, double accel, double v_min, double v_max, double dt, double *dist,
                     double *end_speed) {
    double ramp_end = speed + accel * dt;
    if (ramp_end > v_max || ramp_end < v_min) { /* reaches a bound at t*, then holds it */
        double bound = ramp_end > v_max ? v_max : v_min;
        double t_star = (bound - speed) / accel;
        *end_speed = bound;
        *dist = 0.5 * (speed + bound) * t_star + bound * (dt - t_star);
    } else {
        *end_speed = ramp_end;
        *dist = speed * dt + 0.5 * accel * dt * dt;
    }
}

/* rlorca.dynamics.bicycle.step_one */
static void bicycle_step(const Params *p, const double *state, const double action[2], double next[4],
                         double vel[2]) {
    double dt = p->dt, steer = clampd(action[0], -p->max_steer, p->max_steer);
    double accel = clampd(action[1], -p->max_accel, p->max_accel);
    double speed = clampd(state[3], p->min_speed, p->max_speed), l_r = p->l_r, dist, end_speed;
    double beta = atan(l_r / (p->l_f + l_r) * tan(steer));
    ramp_one(speed, accel, p->min_speed, p->max_speed, dt, &dist, &end_speed);
    double half_turn = 0.5 * dist * sin(beta) / l_r;
    double chord = dist * (half_turn != 0.0 ? sin(half_turn) / half_turn : 1.0);
    double theta = state[2] + beta + half_turn, dx = chord * cos(theta), dy = chord * sin(theta);
    next[0] = state[0] + dx;
    next[1] = state[1] + dy;
    next[2] = state[2] + 2.0 * half_turn;
    next[3] = end_speed;
    vel[0] = dx / dt;
    vel[1] = dy / dt;
}

/* rlorca.dynamics.unicycle.step_one */
static void unicycle_step(const Params *p, const double *state, const double action[2], double next[4],
                          double vel[2]) {
    double dt = p->dt, omega = clampd(action[0], -p->max_yaw_rate, p->max_yaw_rate);
    double accel = clampd(action[1], -p->max_accel, p->max_accel);
    double speed = clampd(state[3], p->min_speed, p->max_speed), dist, end_speed;
    ramp_one(speed, accel, p->min_speed, p->max_speed, dt, &dist, &end_speed);
    double half = 0.5 * omega * dt;
    double chord = dist * (half != 0.0 ? sin(half) / half : 1.0);
    double theta = state[2] + half, dx = chord * cos(theta), dy = chord * sin(theta);
    next[0] = state[0] + dx;
    next[1] = state[1] + dy;
    next[2] = state[2] + 2.0 * half;
    next[3] = end_speed;
    vel[0] = dx / dt;
    vel[1] = dy / dt;
}

/* rlorca.dynamics.double_integrator.step_one */
static void double_integrator_step(const Params *p, const double *state, const double action[2], double next[4],
                                   double vel[2]) {
    double dt = p->dt, a_lat = action[0], a_lon = action[1];
    double norm = sqrt(a_lat * a_lat + a_lon * a_lon);
    if (norm > p->max_accel) { /* onto the disc |a| <= max_accel */
        double k = p->max_accel / norm;
        a_lat = a_lat * k;
        a_lon = a_lon * k;
    }
    double psi = state[2], speed = clampd(state[3], 0.0, p->max_speed);
    double ux = cos(psi), uy = sin(psi), nx = -sin(psi), ny = cos(psi);
    double wx = speed * ux, wy = speed * uy;
    double ex = wx + dt * (a_lon * ux + a_lat * nx), ey = wy + dt * (a_lon * uy + a_lat * ny);
    double raw = sqrt(ex * ex + ey * ey);
    if (raw > p->max_speed) { /* the speed limit, at the end of the step */
        double k = p->max_speed / raw;
        ex = ex * k;
        ey = ey * k;
    }
    double mx = 0.5 * (wx + ex), my = 0.5 * (wy + ey), end_speed = sqrt(ex * ex + ey * ey);
    double along = ex * ux + ey * uy, across = ux * ey - uy * ex;
    next[0] = state[0] + dt * mx;
    next[1] = state[1] + dt * my;
    next[2] = psi + (end_speed > 1e-12 ? atan2(across, along) : 0.0);
    next[3] = end_speed;
    vel[0] = mx;
    vel[1] = my;
}

typedef void (*StepOne)(const Params *p, const double *state, const double action[2], double next[4], double vel[2]);
#define AS_STEP(name, text) name##_step_of,
#define BICYCLE_step_of bicycle_step
#define UNICYCLE_step_of unicycle_step
#define DOUBLE_INTEGRATOR_step_of double_integrator_step
static const StepOne STEP_TABLE[MODEL_COUNT] = {MODELS(AS_STEP)}; /* by MODELS' order */
#undef AS_STEP
#undef BICYCLE_step_of
#undef UNICYCLE_step_of
#undef DOUBLE_INTEGRATOR_step_of

/* rlorca.dynamics.roll_forward: state[4] and vel[2] stepped in place under each of the
 * `count` physical actions[2 * count] for one dt */
static void roll_forward(const Params *p, double state[4], double vel[2], const double *actions, Py_ssize_t count) {
    StepOne step = STEP_TABLE[(int)p->model];
    for (Py_ssize_t t = 0; t < count; ++t) {
        double next[4];
        step(p, state, actions + 2 * t, next, vel);
        memcpy(state, next, sizeof next);
    }
}

/* rlorca.decision.stale_margins: margins[m] [m] of the m neighbours at pos[2 m] with velocities
 * vel[2 m], for an agent at (x, y) moving at (vx, vy), on data `age` [s] old */
static void stale_margins(double x, double y, double vx, double vy, const double *pos, const double *vel,
                          Py_ssize_t m, double age, double *margins) {
    for (Py_ssize_t j = 0; j < m; ++j) {
        double ox = pos[2 * j] - x, oy = pos[2 * j + 1] - y, distance = sqrt(ox * ox + oy * oy);
        double ex = 0.0, ey = 0.0;
        if (!(distance <= 1e-9)) { /* np.maximum(distance, 1e-9): distance itself here */
            ex = ox / distance;
            ey = oy / distance;
        }
        double mine = ex * vx + ey * vy, theirs = ex * vel[2 * j] + ey * vel[2 * j + 1];
        double least = isnan(mine) || isnan(theirs) ? NAN : (mine < theirs ? mine : theirs); /* np.minimum */
        margins[j] = age * (isnan(least) ? least : (least > 0.0 ? least : 0.0));           /* np.maximum */
    }
}

/* ---- reading the tick's arguments ---------------------------------------------------------- */

/* n doubles from a tuple or list of numbers, or a float64 buffer of n items (any shape, C
 * contiguous or one-dimensional with a stride) */
static int read_doubles(PyObject *obj, const char *name, double *dst, Py_ssize_t n) {
    if (PyTuple_Check(obj) || PyList_Check(obj)) {
        if (PySequence_Fast_GET_SIZE(obj) != n) {
            PyErr_Format(PyExc_ValueError, "OneAgent.decide: %s holds %zd numbers, expected %zd", name,
                         PySequence_Fast_GET_SIZE(obj), n);
            return -1;
        }
        PyObject **items = PySequence_Fast_ITEMS(obj);
        for (Py_ssize_t j = 0; j < n; ++j) {
            dst[j] = PyFloat_AsDouble(items[j]);
            if (dst[j] == -1.0 && PyErr_Occurred()) return -1;
        }
        return 0;
    }
    Py_buffer b;
    if (PyObject_GetBuffer(obj, &b, PyBUF_STRIDED_RO | PyBUF_FORMAT) < 0) return -1;
    int ok = b.itemsize == sizeof(double) && b.format && strcmp(b.format, "d") == 0 && b.len == n * b.itemsize &&
             (b.ndim <= 1 || PyBuffer_IsContiguous(&b, 'C'));
    if (ok) {
        Py_ssize_t stride = b.ndim == 1 ? b.strides[0] : (Py_ssize_t)sizeof(double);
        for (Py_ssize_t j = 0; j < n; ++j) memcpy(dst + j, (const char *)b.buf + j * stride, sizeof(double));
    } else {
        PyErr_Format(PyExc_ValueError, "OneAgent.decide: %s is not %zd float64 numbers", name, n);
    }
    PyBuffer_Release(&b);
    return ok ? 0 : -1;
}

/* A float64 buffer of shape (M, cols) (any strides) into b; returns M, or -1 with an error */
static Py_ssize_t get_rows(PyObject *obj, const char *name, Py_ssize_t cols, Py_buffer *b) {
    if (PyObject_GetBuffer(obj, b, PyBUF_STRIDED_RO | PyBUF_FORMAT) < 0) return -1;
    if (b->itemsize != sizeof(double) || !b->format || strcmp(b->format, "d") != 0 ||
        !(b->ndim == 2 ? b->shape[1] == cols : b->ndim == 1 && cols == 1)) {
        PyErr_Format(PyExc_ValueError, "OneAgent.decide: %s is not float64 of shape (M, %zd)", name, cols);
        PyBuffer_Release(b);
        return -1;
    }
    return b->shape[0];
}

/* Column `col` of `b` (rows of get_rows) into dst[stride * j + offset] for its M rows */
static void copy_column(const Py_buffer *b, Py_ssize_t col, double *dst, Py_ssize_t stride, Py_ssize_t offset) {
    Py_ssize_t row_step = b->strides[0], col_step = b->ndim == 2 ? b->strides[1] : 0;
    for (Py_ssize_t j = 0; j < b->shape[0]; ++j)
        memcpy(dst + stride * j + offset, (const char *)b->buf + j * row_step + col * col_step, sizeof(double));
}

/* ---- the object ------------------------------------------------------------------------------ */

typedef struct {
    PyObject_HEAD
    Params p;
    Statuses st;
    int method, k_max, slots, have_policy, have_map, ready; /* ready: made, every check passed */
    const Model *model;
    Policy pol;
    ObstacleMap om;
    Py_buffer b_widths, b_theta, b_inv, b_opts, b_odirs, b_onext, b_oprev, b_oconvex;
#define AS_BUFFER(name, ctype, code, fixed, per_k, per_line) Py_buffer b_##name;
    OUTPUTS(AS_BUFFER)
#undef AS_BUFFER
    int have_outputs;
    Outputs out;
    /* the tick's inputs, row 0 of a batch of one */
    double state[4], velocity[2], goal[2], nudge, radius, own_radius;
    uint8_t arrived, backing;
    int64_t skip;
    Inputs in;
    /* the others (copied contiguous: pos, vel, radius) and the scratch, grown as needed */
    Py_ssize_t capacity;
    double *pos, *vel, *rad, *pending;
    Py_ssize_t pending_capacity;
    Candidates cand;
    Scratch scratch;
} OneAgentObject;

static void one_agent_dealloc(OneAgentObject *self) {
    if (self->have_policy) {
        PyBuffer_Release(&self->b_widths);
        PyBuffer_Release(&self->b_theta);
        PyBuffer_Release(&self->b_inv);
    }
    if (self->have_map) {
        PyBuffer_Release(&self->b_opts);
        PyBuffer_Release(&self->b_odirs);
        PyBuffer_Release(&self->b_onext);
        PyBuffer_Release(&self->b_oprev);
        PyBuffer_Release(&self->b_oconvex);
    }
    if (self->have_outputs) {
#define RELEASE(name, ctype, code, fixed, per_k, per_line) PyBuffer_Release(&self->b_##name);
        OUTPUTS(RELEASE)
#undef RELEASE
    }
    PyMem_Free(self->pos);
    PyMem_Free(self->vel);
    PyMem_Free(self->rad);
    PyMem_Free(self->pending);
    PyMem_Free(self->cand.d);
    PyMem_Free(self->cand.i);
    PyMem_Free(self->scratch.edges);
    PyMem_Free(self->scratch.projected);
    PyMem_Free(self->scratch.qp);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* OneAgent(params, policy, radius, obst_points, obst_dirs, obst_next, obst_prev, obst_convex,
 * <OUTPUTS>): decide()'s arguments but the tick's, each OUTPUT a buffer for one agent */
static int one_agent_init(OneAgentObject *self, PyObject *args, PyObject *kwargs) {
    static char *kwlist[] = {"params", "policy", "radius", "obst_points", "obst_dirs", "obst_next", "obst_prev",
                             "obst_convex",
#define AS_NAME(name, ctype, code, fixed, per_k, per_line) #name,
                             OUTPUTS(AS_NAME)
#undef AS_NAME
                             NULL};
    if (self->have_outputs || self->have_map) {
        PyErr_SetString(PyExc_TypeError, "OneAgent: already made");
        return -1;
    }
    PyObject *params_dict, *policy_obj;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs,
                                     "OOdy*y*y*y*y*"
#define AS_OUT_FMT(name, ctype, code, fixed, per_k, per_line) "w*"
                                     OUTPUTS(AS_OUT_FMT)
#undef AS_OUT_FMT
                                     ":OneAgent",
                                     kwlist, &params_dict, &policy_obj, &self->own_radius, &self->b_opts,
                                     &self->b_odirs, &self->b_onext, &self->b_oprev, &self->b_oconvex
#define AS_ADDR(name, ctype, code, fixed, per_k, per_line) , &self->b_##name
                                     OUTPUTS(AS_ADDR)
#undef AS_ADDR
                                     ))
        return -1;
    self->have_map = self->have_outputs = 1;
    if (read_params(params_dict, &self->p, &self->st, &self->method) < 0) return -1;
    self->k_max = (int)self->p.max_neighbours;
    self->model = MODEL_TABLE[(int)self->p.model];
    if (map_of(&self->b_opts, &self->b_odirs, &self->b_onext, &self->b_oprev, &self->b_oconvex, &self->om) < 0)
        return -1;
    self->slots = self->k_max + (int)self->om.count;
#define CHECK(name, ctype, code, fixed, per_k, per_line)                                                     \
    if (check_buffer(&self->b_##name, #name, sizeof(ctype), 1,                                               \
                     (fixed) + (per_k) * self->k_max + (per_line) * self->slots) < 0)                       \
        return -1;
    OUTPUTS(CHECK)
#undef CHECK
#define TAKE(name, ctype, code, fixed, per_k, per_line) self->out.name = self->b_##name.buf;
    OUTPUTS(TAKE)
#undef TAKE
    if (self->method != METHOD_ORCA) {
        if (!PyArg_ParseTuple(policy_obj, "y*y*y*", &self->b_widths, &self->b_theta, &self->b_inv)) return -1;
        self->have_policy = 1;
        if (policy_of(&self->b_widths, &self->b_theta, &self->b_inv, &self->pol) < 0) return -1;
    }
    self->skip = -1;
    self->in = (Inputs){self->state, self->velocity, self->goal, &self->arrived, &self->backing, &self->nudge,
                        &self->radius, &self->skip};
    self->scratch.edges = PyMem_Malloc((self->om.count > 0 ? self->om.count : 1) * sizeof(EdgeNear));
    self->scratch.projected = PyMem_Malloc(4 * (size_t)self->slots * sizeof(double));
    self->scratch.qp = PyMem_Malloc(qp_scratch_size((size_t)self->slots) * sizeof(double));
    if (!self->scratch.edges || !self->scratch.projected || !self->scratch.qp) {
        PyErr_NoMemory();
        return -1;
    }
    self->ready = 1;
    return 0;
}

/* Room for m others and `count` pending actions */
static int one_agent_reserve(OneAgentObject *self, Py_ssize_t m, Py_ssize_t count) {
    if (m > self->capacity) {
        Py_ssize_t room = m > 2 * self->capacity ? m : 2 * self->capacity;
        double *pos = PyMem_Realloc(self->pos, 2 * room * sizeof(double));
        if (pos) self->pos = pos;
        double *vel = PyMem_Realloc(self->vel, 2 * room * sizeof(double));
        if (vel) self->vel = vel;
        double *rad = PyMem_Realloc(self->rad, room * sizeof(double));
        if (rad) self->rad = rad;
        double *d = PyMem_Realloc(self->cand.d, room * sizeof(double));
        if (d) self->cand.d = d;
        int64_t *i = PyMem_Realloc(self->cand.i, room * sizeof(int64_t));
        if (i) self->cand.i = i;
        if (!pos || !vel || !rad || !d || !i) {
            PyErr_NoMemory();
            return -1;
        }
        self->capacity = room;
    }
    if (count > self->pending_capacity) {
        double *pending = PyMem_Realloc(self->pending, 2 * count * sizeof(double));
        if (!pending) {
            PyErr_NoMemory();
            return -1;
        }
        self->pending = pending;
        self->pending_capacity = count;
    }
    return 0;
}

/* The pending actions, a sequence of (turn, accel) pairs, into self->pending; returns how many */
static Py_ssize_t read_pending(OneAgentObject *self, PyObject *obj) {
    PyObject *seq = PySequence_Fast(obj, "OneAgent.decide: pending must be a sequence of action pairs");
    if (!seq) return -1;
    Py_ssize_t count = PySequence_Fast_GET_SIZE(seq);
    if (one_agent_reserve(self, 0, count) < 0) count = -1;
    for (Py_ssize_t t = 0; t < count; ++t)
        if (read_doubles(PySequence_Fast_GET_ITEM(seq, t), "a pending action", self->pending + 2 * t, 2) < 0) {
            count = -1;
            break;
        }
    Py_DECREF(seq);
    return count;
}

/* decide(state, velocity, goal, others, others_vel, others_radius, arrived, backing, nudge
 * [, pending, age]): the decision of this agent, written into its OUTPUTS as decide()'s row 0.
 * others: (M, 2) positions with others_vel (M, 2), or (M, 4) rows x, y, vx, vy with others_vel
 * None; others_radius (M,) or None (the agent's own radius). pending: the physical actions,
 * one a tick, the agent's state is first rolled forward over (None or empty: none); age [s]:
 * how old the others' data are (they are moved on by velocity * age and their discs grown by
 * stale_margins; 0: as they are). Returns (status, neighbours chosen, obstacle lines, action[0],
 * action[1], combined[0], combined[1], violation, backing): what an agent process sends of it
 * (the `orca` method's action and combined are its robot's tracking, in Python: 0 here). */
static PyObject *one_agent_decide(OneAgentObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (!self->ready) {
        PyErr_SetString(PyExc_TypeError, "OneAgent.decide: the OneAgent was not made (OneAgent(...) failed)");
        return NULL;
    }
    if (nargs != 9 && nargs != 11) {
        PyErr_SetString(PyExc_TypeError, "OneAgent.decide takes 9 or 11 arguments");
        return NULL;
    }
    if (read_doubles(args[0], "state", self->state, self->model->state_size) < 0 ||
        read_doubles(args[1], "velocity", self->velocity, 2) < 0 || read_doubles(args[2], "goal", self->goal, 2) < 0)
        return NULL;
    int arrived = PyObject_IsTrue(args[6]), backing = PyObject_IsTrue(args[7]);
    double nudge = PyFloat_AsDouble(args[8]), age = 0.0;
    if (arrived < 0 || backing < 0 || (nudge == -1.0 && PyErr_Occurred())) return NULL;
    Py_ssize_t count = 0;
    if (nargs == 11) {
        if (args[9] != Py_None && (count = read_pending(self, args[9])) < 0) return NULL;
        age = PyFloat_AsDouble(args[10]);
        if (age == -1.0 && PyErr_Occurred()) return NULL;
    }
    Py_buffer b_pos, b_vel = {0}, b_rad = {0};
    int rows4 = args[4] == Py_None, with_radius = args[5] != Py_None;
    Py_ssize_t m = get_rows(args[3], "others", rows4 ? 4 : 2, &b_pos);
    if (m < 0) return NULL;
    PyObject *result = NULL;
    if (!rows4 && get_rows(args[4], "others_vel", 2, &b_vel) != m) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "OneAgent.decide: others_vel is not (M, 2)");
        if (b_vel.obj) PyBuffer_Release(&b_vel);
        b_vel.obj = NULL;
        goto done;
    }
    if (with_radius && get_rows(args[5], "others_radius", 1, &b_rad) != m) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "OneAgent.decide: others_radius is not (M,)");
        if (b_rad.obj) PyBuffer_Release(&b_rad);
        b_rad.obj = NULL;
        goto done;
    }
    if (one_agent_reserve(self, m, 0) < 0) goto done;
    copy_column(&b_pos, 0, self->pos, 2, 0);
    copy_column(&b_pos, 1, self->pos, 2, 1);
    copy_column(rows4 ? &b_pos : &b_vel, rows4 ? 2 : 0, self->vel, 2, 0);
    copy_column(rows4 ? &b_pos : &b_vel, rows4 ? 3 : 1, self->vel, 2, 1);
    if (with_radius) copy_column(&b_rad, 0, self->rad, 1, 0);
    else
        for (Py_ssize_t j = 0; j < m; ++j) self->rad[j] = self->own_radius;
    self->arrived = (uint8_t)arrived;
    self->backing = (uint8_t)backing;
    self->nudge = nudge;
    self->radius = self->own_radius;
    roll_forward(&self->p, self->state, self->velocity, self->pending, count);
    if (age != 0.0) { /* the others moved on, each disc grown by what it could take from the gap */
        for (Py_ssize_t j = 0; j < 2 * m; ++j) self->pos[j] = self->pos[j] + self->vel[j] * age;
        double *margins = self->cand.d; /* free until the neighbour search */
        stale_margins(self->state[0], self->state[1], self->velocity[0], self->velocity[1], self->pos, self->vel, m,
                      age, margins);
        for (Py_ssize_t j = 0; j < m; ++j) self->rad[j] = self->rad[j] + margins[j];
    }
    Others others = {self->pos, self->vel, self->rad, m, NULL, NULL, NULL, 0.0, 0.0, 0.0, 0, 0, 0};
    decide_agent(&self->p, &self->st, self->model, &self->pol, self->method, &self->in, 0, &others, self->k_max,
                 &self->cand, &self->om, self->slots, &self->scratch, &self->out);
    const double *action = self->out.actions, *combined = self->out.combined;
    result = Py_BuildValue("(iLLddddNN)", (int)self->out.status[0],
                           (long long)(self->out.count[0] - self->out.obstacle_count[0]),
                           (long long)self->out.obstacle_count[0], action[0], action[1], combined[0], combined[1],
                           PyFloat_FromDouble(self->out.violation[0]), PyBool_FromLong(self->out.backed[0]));
done:
    PyBuffer_Release(&b_pos);
    if (b_vel.obj) PyBuffer_Release(&b_vel);
    if (b_rad.obj) PyBuffer_Release(&b_rad);
    return result;
}

/* binding(tol) -> how many of the last decision's lines in action space bind at its action,
 * |rows u - rhs| <= tol with u = action / action_scale: swarm.diagnostics.binding_count */
static PyObject *one_agent_binding(OneAgentObject *self, PyObject *arg) {
    if (!self->ready) {
        PyErr_SetString(PyExc_TypeError, "OneAgent.binding: the OneAgent was not made (OneAgent(...) failed)");
        return NULL;
    }
    double tol = PyFloat_AsDouble(arg), scale[2];
    if (tol == -1.0 && PyErr_Occurred()) return NULL;
    self->model->action_scale(&self->p, scale);
    double u0 = self->out.actions[0] / scale[0], u1 = self->out.actions[1] / scale[1];
    long count = 0;
    for (int64_t j = 0; j < self->out.count[0]; ++j)
        count += fabs(self->out.rows[2 * j] * u0 + self->out.rows[2 * j + 1] * u1 - self->out.rhs[j]) <= tol;
    return PyLong_FromLong(count);
}

/* The state and velocity decide() last decided from (rolled forward over its pending actions) */
static PyObject *one_agent_ahead(OneAgentObject *self, PyObject *unused) {
    return Py_BuildValue("((dddd)(dd))", self->state[0], self->state[1], self->state[2], self->state[3],
                         self->velocity[0], self->velocity[1]);
}

static PyMethodDef one_agent_methods[] = {
    {"decide", (PyCFunction)(void (*)(void))one_agent_decide, METH_FASTCALL,
     "decide(state, velocity, goal, others, others_vel, others_radius, arrived, backing, nudge[, pending, age]) -> "
     "(status, neighbours, obstacle lines): this agent's decision, into its OUTPUTS (see rlorca/_one_agent.h)."},
    {"binding", (PyCFunction)one_agent_binding, METH_O,
     "binding(tol) -> how many of the last decision's lines bind at its action (swarm.diagnostics.binding_count)."},
    {"ahead", (PyCFunction)one_agent_ahead, METH_NOARGS,
     "ahead() -> (state, velocity): what the last decide() decided from, rolled forward over its pending actions."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject OneAgentType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rlorca._kernel.OneAgent",
    .tp_basicsize = sizeof(OneAgentObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "OneAgent(params, policy, radius, obst_*, <OUTPUTS>): one agent's decision, its parameters, policy, "
              "map and output buffers kept between calls of decide().",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)one_agent_init,
    .tp_dealloc = (destructor)one_agent_dealloc,
    .tp_methods = one_agent_methods,
};

/* ---- one agent's detour, from its view as it came (rlorca.detour.OneDetour) --------------- */

/* OneDetour(radius, max_neighbours, sensing_range, safety_margin, ring, cos_side, grow, slack):
 * rlorca.detour.detour_goal for one agent that picks the neighbours it goes round from a view's
 * rows itself, its K nearest strictly within range (select_neighbours: the decision's choice,
 * rlorca.neighbours.nearest_within's) taken in index order, the walls among them round which
 * detour_agent searches; its scratch kept between calls. */
typedef struct {
    PyObject_HEAD
    DetourShape sh;
    Py_buffer b_ring;
    int have_ring, k;
    double radius, sensing_range, margin;
    Py_ssize_t capacity; /* rows the candidates and positions have room for */
    double *pos;
    Candidates cand;
    double *heap_d; /* DetourScratch's doubles, then c, rr, kc, kr */
    int *heap_i;    /* previous, then seen */
    uint8_t *heap_u;
    int64_t *chosen;
} OneDetourObject;

static void one_detour_dealloc(OneDetourObject *self) {
    if (self->have_ring) PyBuffer_Release(&self->b_ring);
    PyMem_Free(self->pos);
    PyMem_Free(self->cand.d);
    PyMem_Free(self->cand.i);
    PyMem_Free(self->heap_d);
    PyMem_Free(self->heap_i);
    PyMem_Free(self->heap_u);
    PyMem_Free(self->chosen);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int one_detour_init(OneDetourObject *self, PyObject *args, PyObject *kwargs) {
    static char *kwlist[] = {"radius", "max_neighbours", "sensing_range", "safety_margin", "ring", "cos_side", "grow",
                             "slack", NULL};
    if (self->have_ring) {
        PyErr_SetString(PyExc_TypeError, "OneDetour: already made");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "diddy*ddd:OneDetour", kwlist, &self->radius, &self->k,
                                     &self->sensing_range, &self->margin, &self->b_ring, &self->sh.cos_side,
                                     &self->sh.grow, &self->sh.slack))
        return -1;
    self->have_ring = 1;
    self->sh.ring = self->b_ring.buf;
    self->sh.sides = (int)(self->b_ring.len / (Py_ssize_t)(2 * sizeof(double)));
    if (self->k < 1 || self->k > MAX_K || self->sh.sides < 1 ||
        self->b_ring.len != self->sh.sides * (Py_ssize_t)(2 * sizeof(double))) {
        PyErr_SetString(PyExc_ValueError, "OneDetour: max_neighbours out of [1, 256] or ring not S x 2 float64");
        return -1;
    }
    Py_ssize_t k = self->k, nodes = 2 + (Py_ssize_t)self->sh.sides * k;
    self->heap_d = PyMem_Malloc(sizeof(double) * (size_t)(5 * nodes + 6 * k));
    self->heap_i = PyMem_Malloc(sizeof(int) * (size_t)(nodes + k));
    self->heap_u = PyMem_Malloc((size_t)nodes);
    self->chosen = PyMem_Malloc(sizeof(int64_t) * (size_t)k);
    if (!self->heap_d || !self->heap_i || !self->heap_u || !self->chosen) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* goal(position, goal, others, others_radius, walls) -> None, or (first_x, first_y, length):
 * position a float64 buffer of at least 2 numbers (a view's state will do), goal 2 numbers,
 * others (M, C) float64 rows x, y, ... (C >= 2; a view's neighbours), others_radius (M,) or
 * None (the agent's own radius), walls M bytes (which of the others may be gone round: nonzero).
 * None: the goal stays as it is (nobody to go round among the K nearest, the straight way
 * clear, or no way round); else the point the path's first leg leads to and its length. */
static PyObject *one_detour_goal(OneDetourObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (!self->chosen) {
        PyErr_SetString(PyExc_TypeError, "OneDetour.goal: the OneDetour was not made (OneDetour(...) failed)");
        return NULL;
    }
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "OneDetour.goal takes 5 arguments");
        return NULL;
    }
    double goal[2];
    if (read_doubles(args[1], "goal", goal, 2) < 0) return NULL;
    Py_buffer b_own, b_rows, b_rad = {0}, b_walls;
    if (PyObject_GetBuffer(args[0], &b_own, PyBUF_STRIDED_RO | PyBUF_FORMAT) < 0) return NULL;
    double x, y;
    int own_ok = b_own.itemsize == sizeof(double) && b_own.format && strcmp(b_own.format, "d") == 0 &&
                 b_own.ndim == 1 && b_own.shape[0] >= 2;
    if (own_ok) {
        memcpy(&x, b_own.buf, sizeof x);
        memcpy(&y, (const char *)b_own.buf + b_own.strides[0], sizeof y);
    }
    PyBuffer_Release(&b_own);
    if (!own_ok) {
        PyErr_SetString(PyExc_ValueError, "OneDetour.goal: position is not a float64 vector of at least 2");
        return NULL;
    }
    if (PyObject_GetBuffer(args[2], &b_rows, PyBUF_STRIDED_RO | PyBUF_FORMAT) < 0) return NULL;
    PyObject *result = NULL;
    int have_walls = 0;
    if (b_rows.itemsize != sizeof(double) || !b_rows.format || strcmp(b_rows.format, "d") != 0 || b_rows.ndim != 2 ||
        b_rows.shape[1] < 2) {
        PyErr_SetString(PyExc_ValueError, "OneDetour.goal: others is not float64 of shape (M, C), C >= 2");
        goto done;
    }
    Py_ssize_t m = b_rows.shape[0];
    if (args[3] != Py_None && get_rows(args[3], "others_radius", 1, &b_rad) != m) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "OneDetour.goal: others_radius is not (M,)");
        goto done;
    }
    if (PyObject_GetBuffer(args[4], &b_walls, PyBUF_SIMPLE) < 0) goto done;
    have_walls = 1;
    if (b_walls.len != m) {
        PyErr_SetString(PyExc_ValueError, "OneDetour.goal: walls is not M bytes");
        goto done;
    }
    if (m > self->capacity) {
        Py_ssize_t room = m > 2 * self->capacity ? m : 2 * self->capacity;
        double *pos = PyMem_Realloc(self->pos, 2 * room * sizeof(double));
        if (pos) self->pos = pos;
        double *d = PyMem_Realloc(self->cand.d, room * sizeof(double));
        if (d) self->cand.d = d;
        int64_t *i = PyMem_Realloc(self->cand.i, room * sizeof(int64_t));
        if (i) self->cand.i = i;
        if (!pos || !d || !i) {
            PyErr_NoMemory();
            goto done;
        }
        self->capacity = room;
    }
    copy_column(&b_rows, 0, self->pos, 2, 0);
    copy_column(&b_rows, 1, self->pos, 2, 1);
    const uint8_t *walls = b_walls.buf;
    Others o = {self->pos, NULL, NULL, m, NULL, NULL, NULL, 0.0, 0.0, 0.0, 0, 0, 0};
    int k = select_neighbours(self->sensing_range, &o, x, y, -1, self->k, &self->cand, self->chosen);
    Py_ssize_t nodes = 2 + (Py_ssize_t)self->sh.sides * self->k;
    double *c = self->heap_d + 5 * nodes, *rr = c + 2 * self->k, *kc = rr + self->k, *kr = kc + 2 * self->k;
    int *seen = self->heap_i + nodes, walls_seen = 0;
    for (int s = 0; s < k; ++s) { /* in index order (insertion) */
        int at = s;
        while (at > 0 && seen[at - 1] > self->chosen[s]) seen[at] = seen[at - 1], --at;
        seen[at] = (int)self->chosen[s];
    }
    Py_ssize_t rad_step = b_rad.obj ? b_rad.strides[0] : 0;
    for (int s = 0; s < k; ++s)
        if (walls[seen[s]]) {
            c[2 * walls_seen] = self->pos[2 * seen[s]], c[2 * walls_seen + 1] = self->pos[2 * seen[s] + 1];
            if (b_rad.obj) memcpy(rr + walls_seen, (const char *)b_rad.buf + seen[s] * rad_step, sizeof(double));
            else rr[walls_seen] = self->radius;
            ++walls_seen;
        }
    DetourScratch w = {self->heap_d, self->heap_d + 2 * nodes, self->heap_d + 3 * nodes, self->heap_d + 4 * nodes,
                       self->heap_i, self->heap_u};
    double first[2], length;
    if (walls_seen > 0 &&
        detour_agent(&self->sh, x, y, goal[0], goal[1], self->radius, c, rr, walls_seen, self->margin, kc, kr, &w,
                     first, &length))
        result = Py_BuildValue("(ddd)", first[0], first[1], length);
    else
        result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&b_rows);
    if (b_rad.obj) PyBuffer_Release(&b_rad);
    if (have_walls) PyBuffer_Release(&b_walls);
    return result;
}

static PyMethodDef one_detour_methods[] = {
    {"goal", (PyCFunction)(void (*)(void))one_detour_goal, METH_FASTCALL,
     "goal(position, goal, others, others_radius, walls) -> None or (first_x, first_y, length): the detour's path "
     "round the walls among the K nearest others in range (see rlorca/_one_agent.h)."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject OneDetourType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rlorca._kernel.OneDetour",
    .tp_basicsize = sizeof(OneDetourObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "OneDetour(radius, max_neighbours, sensing_range, safety_margin, ring, cos_side, grow, slack): one "
              "agent's detour round the walls among its K nearest, its scratch kept between calls of goal().",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)one_detour_init,
    .tp_dealloc = (destructor)one_detour_dealloc,
    .tp_methods = one_detour_methods,
};

/* ---- the nudge (rlorca.nudge) ------------------------------------------------------------ */

/* SplitMix64's step (rlorca.nudge._mix) */
static inline uint64_t splitmix64(uint64_t z) {
    z = z + 0x9E3779B97F4A7C15ULL;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

/* nudge_at(agent_part, tick) -> float: rlorca.nudge._at, agent_part an integer in [0, 2^64),
 * tick any integer of 64 bits (taken modulo 2^64, as _at's mask does) */
static PyObject *nudge_at_entry(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "nudge_at takes 2 arguments (agent_part, tick)");
        return NULL;
    }
    uint64_t part = PyLong_AsUnsignedLongLong(args[0]);
    if (part == (uint64_t)-1 && PyErr_Occurred()) return NULL;
    long long tick = PyLong_AsLongLong(args[1]);
    if (tick == -1 && PyErr_Occurred()) return NULL;
    uint64_t z = splitmix64(part ^ (uint64_t)tick);
    return PyFloat_FromDouble((double)(z >> 11) * (2.0 / 9007199254740992.0) - 1.0);
}

/* ---- the references' twins, for the tests ------------------------------------------------ */

/* roll_forward(params, state, velocity, pending) -> (state, velocity): rlorca.dynamics.roll_forward */
static PyObject *roll_forward_entry(PyObject *self, PyObject *args) {
    PyObject *params_dict, *state_obj, *vel_obj, *pending_obj;
    if (!PyArg_ParseTuple(args, "OOOO:roll_forward", &params_dict, &state_obj, &vel_obj, &pending_obj)) return NULL;
    Params p;
    Statuses st;
    int method;
    double state[4], vel[2];
    if (read_params(params_dict, &p, &st, &method) < 0 || read_doubles(state_obj, "state", state, 4) < 0 ||
        read_doubles(vel_obj, "velocity", vel, 2) < 0)
        return NULL;
    PyObject *seq = PySequence_Fast(pending_obj, "roll_forward: pending must be a sequence of action pairs");
    if (!seq) return NULL;
    Py_ssize_t count = PySequence_Fast_GET_SIZE(seq);
    double *actions = PyMem_Malloc((count > 0 ? 2 * count : 1) * sizeof(double));
    PyObject *result = NULL;
    if (!actions) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t t = 0; t < count; ++t)
        if (read_doubles(PySequence_Fast_GET_ITEM(seq, t), "a pending action", actions + 2 * t, 2) < 0) goto done;
    roll_forward(&p, state, vel, actions, count);
    result = Py_BuildValue("((dddd)(dd))", state[0], state[1], state[2], state[3], vel[0], vel[1]);
done:
    PyMem_Free(actions);
    Py_DECREF(seq);
    return result;
}

/* stale_margins(position, velocity, others_pos, others_vel, age) -> list: rlorca.decision.stale_margins */
static PyObject *stale_margins_entry(PyObject *self, PyObject *args) {
    PyObject *pos_obj, *vel_obj, *others_obj, *others_vel_obj;
    double age, own[2], own_vel[2];
    if (!PyArg_ParseTuple(args, "OOOOd:stale_margins", &pos_obj, &vel_obj, &others_obj, &others_vel_obj, &age) ||
        read_doubles(pos_obj, "position", own, 2) < 0 || read_doubles(vel_obj, "velocity", own_vel, 2) < 0)
        return NULL;
    Py_buffer b_pos, b_vel;
    Py_ssize_t m = get_rows(others_obj, "others_pos", 2, &b_pos);
    if (m < 0) return NULL;
    Py_ssize_t m_vel = get_rows(others_vel_obj, "others_vel", 2, &b_vel);
    if (m_vel < 0) {
        PyBuffer_Release(&b_pos);
        return NULL;
    }
    PyObject *result = NULL;
    double *buf = PyMem_Malloc((m > 0 ? 5 * m : 1) * sizeof(double));
    if (m_vel != m) {
        PyErr_SetString(PyExc_ValueError, "stale_margins: others_pos and others_vel differ in length");
    } else if (!buf) {
        PyErr_NoMemory();
    } else {
        copy_column(&b_pos, 0, buf, 2, 0);
        copy_column(&b_pos, 1, buf, 2, 1);
        copy_column(&b_vel, 0, buf + 2 * m, 2, 0);
        copy_column(&b_vel, 1, buf + 2 * m, 2, 1);
        stale_margins(own[0], own[1], own_vel[0], own_vel[1], buf, buf + 2 * m, m, age, buf + 4 * m);
        result = PyList_New(m);
        for (Py_ssize_t j = 0; result && j < m; ++j) PyList_SET_ITEM(result, j, PyFloat_FromDouble(buf[4 * m + j]));
    }
    PyMem_Free(buf);
    PyBuffer_Release(&b_pos);
    PyBuffer_Release(&b_vel);
    return result;
}

#endif
