/* Compiled parts of a simulation's control interval: the policy's observation, its MLP, the
 * curve-table interpolation of the targets, and the first pass over a block of gait events.
 *
 * They run once every control interval, between two rollouts of physics steps; in Python their
 * many small numpy calls cost more than the arithmetic (see benchmarks/simulate.py). Python calls
 * them through gaitpredict.kernels, which holds numpy formulations of the same operations in the
 * same order, used where this module is not built; tests/test_kernels.py checks both give the same
 * bits.
 *
 * Arrays arrive through the buffer protocol (no numpy headers needed to build). Floating point is
 * compiled without contraction (-ffp-contract=off), so the vector (AVX2) and plain builds of the
 * layer loop give the same bits.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <math.h>
#include <setjmp.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#define NJ 23 /* actuated joints */

/* The layout (gaitpredict.sim.layout.KERNEL_LAYOUT, in this order), set by configure() when
 * gaitpredict.kernels imports this module: the start of every observation part, the observation's
 * size, the joints' starts in qpos and qvel, the sensor columns of the vertical ground force per
 * foot, the first fall sensor and the leg-collision sensor. */
enum {
    O_ANGLES, O_SPEEDS, O_TARGET_ERROR, O_HEIGHT, O_UP, O_VELOCITY, O_ANGULAR, O_PHASE, O_UP_ERROR, O_HEIGHT_ERROR,
    OBS_SIZE, QPOS_JOINTS, QVEL_JOINTS, SENS_R_VERTICAL, SENS_L_VERTICAL, SENS_FALL_START, SENS_LEGS, LAYOUT_N
};
/* Each observation part's width: the computation fixes them; configure() places the parts. */
static const Py_ssize_t PART_WIDTH[OBS_SIZE] = {NJ, NJ, NJ, 1, 3, 3, 3, 2, 3, 1};
static Py_ssize_t L[LAYOUT_N];
static int configured = 0;
#define OBS L[OBS_SIZE]

/* Loops built twice, for AVX2 and plain x86-64, the better picked at load time (GCC on x86-64
 * Linux); one plain build elsewhere, or with -DGAITPREDICT_PLAIN (tests/test_kernels.py compares
 * the two builds). */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && !defined(GAITPREDICT_PLAIN)
#define VECTOR_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define VECTOR_CLONES
#endif

typedef struct {
    Py_buffer view;
    int held;
} buf_t;

/* Borrow a C-contiguous buffer of n items of the struct format fmt ("d" or "f"); on error set a
 * Python exception naming the argument. */
static int borrow(PyObject *obj, buf_t *b, const char *fmt, Py_ssize_t n, int writable, const char *name) {
    b->held = 0;
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous %sarray", name, writable ? "writable " : "");
        return -1;
    }
    b->held = 1;
    const char *f = b->view.format ? b->view.format : "B";
    if (f[0] == '=' || f[0] == '<' || f[0] == '@') f++;
    Py_ssize_t size = b->view.itemsize ? b->view.len / b->view.itemsize : 0;
    if (f[0] != fmt[0] || f[1] != 0 || (n >= 0 && size != n)) {
        if (n >= 0)
            PyErr_Format(PyExc_ValueError, "%s: expected %zd values of type '%s', found %zd of type '%s'", name, n,
                         fmt, size, f);
        else
            PyErr_Format(PyExc_ValueError, "%s: expected values of type '%s', found type '%s'", name, fmt, f);
        return -1;
    }
    return 0;
}

static void release(buf_t *bufs, int n) {
    for (int i = 0; i < n; i++)
        if (bufs[i].held) PyBuffer_Release(&bufs[i].view);
}

/* The observation of one state (Simulator.observation has the layout); refp: NULL for none. */
static void observe_one(const double *qpos, const double *qvel, const double *R, const double *ref, double phase,
                        const double *refp, double *o) {
    const double *qj = qpos + L[QPOS_JOINTS], *vj = qvel + L[QVEL_JOINTS];
    double *angles = o + L[O_ANGLES], *speeds = o + L[O_SPEEDS], *error = o + L[O_TARGET_ERROR];
    for (int j = 0; j < NJ; j++) {
        angles[j] = qj[j];
        speeds[j] = vj[j] * 0.1;
        error[j] = ref[j] - qj[j];
    }
    double *height = o + L[O_HEIGHT], *up_h = o + L[O_UP], *vel = o + L[O_VELOCITY], *ang = o + L[O_ANGULAR];
    height[0] = qpos[1];
    /* heading yaw from the pelvis forward axis (first column of the quaternion's rotation) */
    const double *q = qpos + 3;
    double fwd_x = q[0] * q[0] + q[1] * q[1] - q[2] * q[2] - q[3] * q[3];
    double fwd_z = 2.0 * (q[1] * q[3] - q[0] * q[2]);
    double yaw = atan2(-fwd_z, fwd_x), c = cos(yaw), s = sin(yaw);
    /* world -> heading frame: rotation by -yaw about y */
    double up[3] = {R[1], R[4], R[7]};
    up_h[0] = c * up[0] - s * up[2];
    up_h[1] = up[1];
    up_h[2] = s * up[0] + c * up[2];
    vel[0] = c * qvel[0] - s * qvel[2];
    vel[1] = qvel[1];
    vel[2] = s * qvel[0] + c * qvel[2];
    for (int i = 0; i < 3; i++) /* angular velocity in the world frame (free joint qvel is local) */
        ang[i] = 0.2 * (R[3 * i] * qvel[3] + R[3 * i + 1] * qvel[4] + R[3 * i + 2] * qvel[5]);
    o[L[O_PHASE]] = sin(2.0 * M_PI * phase);
    o[L[O_PHASE] + 1] = cos(2.0 * M_PI * phase);
    double *up_error = o + L[O_UP_ERROR], *height_error = o + L[O_HEIGHT_ERROR];
    for (int i = 0; i < 3; i++) up_error[i] = refp ? refp[i] - up_h[i] : 0.0;
    height_error[0] = refp ? refp[3] - height[0] : 0.0;
}

/* observation(qpos, qvel, pelvis_xmat, ref_q, phase, ref_pelvis | None, out): one state. */
static int check_configured(void) {
    if (!configured) PyErr_SetString(PyExc_RuntimeError, "_native: configure(layout) first (gaitpredict.kernels does)");
    return configured;
}

static PyObject *observation(PyObject *self, PyObject *args) {
    if (!check_configured()) return NULL;
    PyObject *o_qpos, *o_qvel, *o_xmat, *o_ref, *o_refp, *o_out;
    double phase;
    if (!PyArg_ParseTuple(args, "OOOOdOO", &o_qpos, &o_qvel, &o_xmat, &o_ref, &phase, &o_refp, &o_out)) return NULL;
    buf_t b[6] = {{0}};
    int has_refp = o_refp != Py_None;
    if (borrow(o_qpos, &b[0], "d", L[QPOS_JOINTS] + NJ, 0, "qpos") || borrow(o_qvel, &b[1], "d", L[QVEL_JOINTS] + NJ, 0, "qvel") ||
        borrow(o_xmat, &b[2], "d", 9, 0, "pelvis_xmat") || borrow(o_ref, &b[3], "d", NJ, 0, "ref_q") ||
        (has_refp && borrow(o_refp, &b[4], "d", 4, 0, "ref_pelvis")) || borrow(o_out, &b[5], "d", OBS, 1, "out")) {
        release(b, 6);
        return NULL;
    }
    observe_one(b[0].view.buf, b[1].view.buf, b[2].view.buf, b[3].view.buf, phase,
                has_refp ? b[4].view.buf : NULL, b[5].view.buf);
    release(b, 6);
    Py_RETURN_NONE;
}

/* observation_rows(state, qpos_adr, qvel_adr, xmat, ref_q, phase, ref_pelvis, out): the
 * observations of n simulations of a MuJoCo batch, from their state rows (n x nstate: qpos and
 * qvel at the given offsets) and body orientations (n x nbody x 9, the pelvis body 1), with the
 * targets (n x 23), phases (n) and reference pelvis (n x 4) of each, into out (n x obs size). */
static PyObject *observation_rows(PyObject *self, PyObject *args) {
    if (!check_configured()) return NULL;
    PyObject *o_state, *o_xmat, *o_ref, *o_phase, *o_refp, *o_out;
    Py_ssize_t qpos_adr, qvel_adr;
    if (!PyArg_ParseTuple(args, "OnnOOOOO", &o_state, &qpos_adr, &qvel_adr, &o_xmat, &o_ref, &o_phase, &o_refp,
                          &o_out))
        return NULL;
    buf_t b[6] = {{0}};
    if (borrow(o_state, &b[0], "d", -1, 0, "state") || borrow(o_xmat, &b[1], "d", -1, 0, "xmat") ||
        borrow(o_phase, &b[2], "d", -1, 0, "phase")) {
        release(b, 6);
        return NULL;
    }
    const Py_ssize_t n = b[2].view.len / (Py_ssize_t)sizeof(double);
    const Py_ssize_t nstate = n ? b[0].view.len / (Py_ssize_t)sizeof(double) / n : 0;
    const Py_ssize_t nx = n ? b[1].view.len / (Py_ssize_t)sizeof(double) / n : 0;
    if (borrow(o_ref, &b[3], "d", n * NJ, 0, "ref_q") || borrow(o_refp, &b[4], "d", n * 4, 0, "ref_pelvis") ||
        borrow(o_out, &b[5], "d", n * OBS, 1, "out")) {
        release(b, 6);
        return NULL;
    }
    if (n * nstate * (Py_ssize_t)sizeof(double) != b[0].view.len || qpos_adr < 0 || qvel_adr < 0 ||
        qpos_adr + L[QPOS_JOINTS] + NJ > nstate || qvel_adr + L[QVEL_JOINTS] + NJ > nstate || nx < 18 || n * nx * (Py_ssize_t)sizeof(double) != b[1].view.len) {
        release(b, 6);
        PyErr_SetString(PyExc_ValueError, "observation_rows: state (n x nstate) and xmat (n x nbody x 9) do not match");
        return NULL;
    }
    const double *state = b[0].view.buf, *xmat = b[1].view.buf, *phase = b[2].view.buf, *ref = b[3].view.buf,
                 *refp = b[4].view.buf;
    double *out = b[5].view.buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *row = state + i * nstate;
        observe_one(row + qpos_adr, row + qvel_adr, xmat + i * nx + 9, ref + i * NJ, phase[i], refp + 4 * i,
                    out + i * OBS);
    }
    release(b, 6);
    Py_RETURN_NONE;
}

/* y = x W + b for W (n_in x n_out, row-major), BLOCK outputs at a time held in registers: every
 * y[j] is summed over the inputs in order, which vectorises without reordering any sum. */
#define BLOCK 32
VECTOR_CLONES static void layer(const float *x, const float *W, const float *bias, float *y, int n_in, int n_out) {
    for (int j0 = 0; j0 < n_out; j0 += BLOCK) {
        float acc[BLOCK] = {0};
        const int nb = n_out - j0 < BLOCK ? n_out - j0 : BLOCK;
        if (nb == BLOCK) {
            for (int i = 0; i < n_in; i++) {
                const float xi = x[i], *w = W + (Py_ssize_t)i * n_out + j0;
                for (int j = 0; j < BLOCK; j++) acc[j] += xi * w[j];
            }
        } else { /* the last, partial block */
            for (int i = 0; i < n_in; i++) {
                const float xi = x[i], *w = W + (Py_ssize_t)i * n_out + j0;
                for (int j = 0; j < nb; j++) acc[j] += xi * w[j];
            }
        }
        for (int j = 0; j < nb; j++) y[j0 + j] = acc[j] + bias[j0 + j];
    }
}

/* tanh in float32 as a rational function (odd degree 13 over even degree 6, on |x| <= 7.9053;
 * the coefficients of Eigen's fast float tanh): within 4e-7 of the exact value, and unlike the
 * library call it vectorises. */
static inline float tanh_f32(float x) {
    const float lim = 7.90531110763549805f;
    x = x < -lim ? -lim : (x > lim ? lim : x);
    const float x2 = x * x;
    float p = -2.76076847742355e-16f;
    p = p * x2 + 2.00018790482477e-13f;
    p = p * x2 + -8.60467152213735e-11f;
    p = p * x2 + 5.12229709037114e-08f;
    p = p * x2 + 1.48572235717979e-05f;
    p = p * x2 + 6.37261928875436e-04f;
    p = p * x2 + 4.89352455891786e-03f;
    float q = 1.19825839466702e-06f;
    q = q * x2 + 1.18534705686654e-04f;
    q = q * x2 + 2.26843463243900e-03f;
    q = q * x2 + 4.89352518554385e-03f;
    return x * p / q;
}

VECTOR_CLONES static void tanh_all(float *y, int n) {
    for (int j = 0; j < n; j++) y[j] = tanh_f32(y[j]);
}

#define MAX_WIDTH 4096

/* mlp(obs, mean, std, params, sizes, out): action = linear head of a tanh MLP on the observation
 * normalised and clipped to +-10, in float32. params: every layer's W (n_in x n_out, row-major)
 * then b, concatenated; sizes: (n_obs, hidden..., n_act). */
static PyObject *mlp(PyObject *self, PyObject *args) {
    PyObject *o_obs, *o_mean, *o_std, *o_params, *sizes, *o_out;
    if (!PyArg_ParseTuple(args, "OOOOO!O", &o_obs, &o_mean, &o_std, &o_params, &PyTuple_Type, &sizes, &o_out))
        return NULL;
    Py_ssize_t nl = PyTuple_GET_SIZE(sizes) - 1;
    if (nl < 1) {
        PyErr_SetString(PyExc_ValueError, "sizes: expected at least (n_obs, n_act)");
        return NULL;
    }
    long dims[16];
    if (nl >= 16) {
        PyErr_SetString(PyExc_ValueError, "sizes: at most 15 layers");
        return NULL;
    }
    Py_ssize_t nparam = 0;
    for (Py_ssize_t i = 0; i <= nl; i++) {
        dims[i] = PyLong_AsLong(PyTuple_GET_ITEM(sizes, i));
        if (dims[i] < 1 || dims[i] > MAX_WIDTH) {
            if (!PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "sizes: expected widths in 1..%d", MAX_WIDTH);
            return NULL;
        }
        if (i) nparam += (dims[i - 1] + 1) * dims[i];
    }
    buf_t b[5] = {{0}};
    if (borrow(o_obs, &b[0], "d", dims[0], 0, "obs") || borrow(o_mean, &b[1], "d", dims[0], 0, "mean") ||
        borrow(o_std, &b[2], "d", dims[0], 0, "std") || borrow(o_params, &b[3], "f", nparam, 0, "params") ||
        borrow(o_out, &b[4], "d", dims[nl], 1, "out")) {
        release(b, 5);
        return NULL;
    }
    const double *obs = b[0].view.buf, *mean = b[1].view.buf, *std = b[2].view.buf;
    const float *p = b[3].view.buf;
    float work[2][MAX_WIDTH];
    float *x = work[0], *y = work[1];
    for (long i = 0; i < dims[0]; i++) {
        double z = (obs[i] - mean[i]) / std[i];
        x[i] = (float)(z < -10.0 ? -10.0 : (z > 10.0 ? 10.0 : z));
    }
    for (Py_ssize_t l = 0; l < nl; l++) {
        long n_in = dims[l], n_out = dims[l + 1];
        layer(x, p, p + n_in * n_out, y, (int)n_in, (int)n_out);
        p += (n_in + 1) * n_out;
        if (l < nl - 1)
            tanh_all(y, (int)n_out);
        float *t = x;
        x = y;
        y = t;
    }
    double *out = b[4].view.buf;
    for (long j = 0; j < dims[nl]; j++) out[j] = (double)x[j];
    release(b, 5);
    Py_RETURN_NONE;
}

/* The first pass over n physics steps (whole intervals of sub): appends each foot-contact change
 * as (step, foot, loaded) to changes (when not NULL; in_contact is updated); returns 1 when a fall,
 * collision or divergence may be in the block, 0 when not, -1 on a Python error. */
static int first_pass(const double *sens, const double *state, Py_ssize_t n, Py_ssize_t ns, Py_ssize_t nx, int sub,
                      int nq, int nv, double first_time, double dt, double contact_n, int in_contact[2],
                      double max_speed, double min_height, PyObject *changes, int *nchanges) {
    const Py_ssize_t foot_col[2] = {L[SENS_R_VERTICAL], L[SENS_L_VERTICAL]};
    int other = 0;
    *nchanges = 0;
    for (Py_ssize_t k = 0; k < n; k++) {
        const double *s = sens + k * ns, *x = state + k * nx;
        if (x[0] < first_time + (k + 0.5) * dt) other = 1; /* MuJoCo reset the state: time went back */
        for (int f = 0; f < 2; f++) {
            const int loaded = s[foot_col[f]] < -contact_n;
            if (loaded != in_contact[f]) {
                in_contact[f] = loaded;
                (*nchanges)++;
                if (changes) {
                    PyObject *c = Py_BuildValue("(nii)", k, f, loaded);
                    int bad = !c || PyList_Append(changes, c) != 0;
                    Py_XDECREF(c);
                    if (bad) return -1;
                }
            }
        }
        for (Py_ssize_t c = L[SENS_FALL_START]; c <= L[SENS_LEGS]; c++)
            if (s[c] != 0.0) other = 1; /* a fall or leg-collision sensor (or a NaN) */
        if ((k + 1) % sub == 0) { /* an interval's end */
            for (int i = 0; i < nq + nv; i++)
                if (!isfinite(x[1 + i])) other = 1;
            for (int i = 0; i < nv; i++)
                if (fabs(x[1 + nq + i]) > max_speed) other = 1;
            if (x[2] < min_height) other = 1; /* qpos[1]: pelvis height */
        }
    }
    return other;
}

/* scan_block(sens, state, sub, nq, nv, first_time, dt, contact_n, in_contact_r, in_contact_l,
 *            max_speed, min_height) -> (other_events, contact_changes)
 * A block of whole control intervals: sensor rows and full physics state rows (time, qpos, qvel,
 * ...). contact_changes: (row, foot, loaded) wherever a foot's contact (vertical force beyond
 * contact_n; foot 0 right, 1 left) differs from the row before (from in_contact_* before the
 * first). other_events is False when nothing else can have happened: at every interval's end the
 * state is finite, no speed exceeds max_speed and the pelvis is above min_height; time never goes
 * back; no fall or leg-collision sensor fires. GaitEvents.scan skips its full (numpy) analysis of
 * such a block, which would find nothing in it. */
static PyObject *scan_block(PyObject *self, PyObject *args) {
    if (!check_configured()) return NULL;
    PyObject *o_sens, *o_state;
    int sub, nq, nv, in_contact[2];
    double first_time, dt, contact_n, max_speed, min_height;
    if (!PyArg_ParseTuple(args, "OOiiidddppdd", &o_sens, &o_state, &sub, &nq, &nv, &first_time, &dt, &contact_n,
                          &in_contact[0], &in_contact[1], &max_speed, &min_height))
        return NULL;
    buf_t b[2] = {{0}};
    if (borrow(o_sens, &b[0], "d", -1, 0, "sens") || borrow(o_state, &b[1], "d", -1, 0, "state")) {
        release(b, 2);
        return NULL;
    }
    int ok = b[0].view.ndim == 2 && b[1].view.ndim == 2 && sub > 0 && b[0].view.shape[0] == b[1].view.shape[0] &&
             b[0].view.shape[0] % sub == 0 && b[0].view.shape[1] > L[SENS_LEGS] && nq > 2 && nv > 0 &&
             b[1].view.shape[1] >= 1 + nq + nv;
    if (!ok) {
        release(b, 2);
        PyErr_SetString(PyExc_ValueError, "scan_block: expected sens and state blocks of whole intervals");
        return NULL;
    }
    PyObject *changes = PyList_New(0);
    int nchanges = 0;
    int other = changes ? first_pass(b[0].view.buf, b[1].view.buf, b[0].view.shape[0], b[0].view.shape[1],
                                     b[1].view.shape[1], sub, nq, nv, first_time, dt, contact_n, in_contact, max_speed,
                                     min_height, changes, &nchanges)
                        : -1;
    release(b, 2);
    if (other < 0) {
        Py_XDECREF(changes);
        return NULL;
    }
    return Py_BuildValue("(NN)", PyBool_FromLong(other), changes);
}

/* quiet_intervals(sens, state, sub, nq, nv, first_times, in_contact, dt, contact_n, max_speed,
 * min_height): the first pass over one interval of each of n simulations (sens n x sub x ns, state
 * n x sub x nx, first_times (n) the time before each interval, in_contact (n x 2) bytes, each
 * foot's contact before it); a list of n bools, True where the interval has no contact change and
 * nothing else to look at. */
static PyObject *quiet_intervals(PyObject *self, PyObject *args) {
    if (!check_configured()) return NULL;
    PyObject *o_sens, *o_state, *o_times, *o_contact;
    int sub, nq, nv;
    double dt, contact_n, max_speed, min_height;
    if (!PyArg_ParseTuple(args, "OOiiiOOdddd", &o_sens, &o_state, &sub, &nq, &nv, &o_times, &o_contact, &dt,
                          &contact_n, &max_speed, &min_height))
        return NULL;
    buf_t b[4] = {{0}};
    if (borrow(o_sens, &b[0], "d", -1, 0, "sens") || borrow(o_state, &b[1], "d", -1, 0, "state") ||
        borrow(o_times, &b[2], "d", -1, 0, "first_times")) {
        release(b, 4);
        return NULL;
    }
    const Py_ssize_t n = b[2].view.len / (Py_ssize_t)sizeof(double);
    if (borrow(o_contact, &b[3], "B", 2 * n, 0, "in_contact")) {
        release(b, 4);
        return NULL;
    }
    int ok = b[0].view.ndim == 3 && b[1].view.ndim == 3 && b[0].view.shape[0] == n && b[1].view.shape[0] == n &&
             b[0].view.shape[1] == sub && b[1].view.shape[1] == sub && b[0].view.shape[2] > L[SENS_LEGS] && nq > 2 &&
             nv > 0 && b[1].view.shape[2] >= 1 + nq + nv;
    if (!ok) {
        release(b, 4);
        PyErr_SetString(PyExc_ValueError, "quiet_intervals: expected sens and state of one interval per simulation");
        return NULL;
    }
    const Py_ssize_t ns = b[0].view.shape[2], nx = b[1].view.shape[2];
    const double *sens = b[0].view.buf, *state = b[1].view.buf, *times = b[2].view.buf;
    const unsigned char *contact = b[3].view.buf;
    PyObject *out = PyList_New(n);
    for (Py_ssize_t i = 0; out && i < n; i++) {
        int feet[2] = {contact[2 * i] != 0, contact[2 * i + 1] != 0}, nchanges;
        int other = first_pass(sens + i * sub * ns, state + i * sub * nx, sub, ns, nx, sub, nq, nv, times[i], dt,
                               contact_n, feet, max_speed, min_height, NULL, &nchanges);
        PyList_SET_ITEM(out, i, PyBool_FromLong(!other && !nchanges));
    }
    release(b, 4);
    return out;
}

/* hermite(y, dy, phase, tx_column, stride_length, out): CurveSet.targets, the cubic Hermite
 * interpolation of a periodic table (n + 1 rows x ncoord: values and phase derivatives at k / n) at
 * unwrapped phases, pelvis_tx (column tx_column, -1: none) advancing one stride length per cycle.
 * The same operations in the same order as the numpy formulation, so the same bits. */
static PyObject *hermite(PyObject *self, PyObject *args) {
    PyObject *o_y, *o_dy, *o_phase, *o_out;
    int tx;
    double stride;
    if (!PyArg_ParseTuple(args, "OOOidO", &o_y, &o_dy, &o_phase, &tx, &stride, &o_out)) return NULL;
    buf_t b[4] = {{0}};
    if (borrow(o_y, &b[0], "d", -1, 0, "y") || borrow(o_dy, &b[1], "d", -1, 0, "dy") ||
        borrow(o_phase, &b[2], "d", -1, 0, "phase") || borrow(o_out, &b[3], "d", -1, 1, "out")) {
        release(b, 4);
        return NULL;
    }
    const Py_ssize_t rows = b[0].view.ndim == 2 ? b[0].view.shape[0] : 0, nc = b[0].view.ndim == 2 ? b[0].view.shape[1] : 0;
    const Py_ssize_t m = b[2].view.len / (Py_ssize_t)sizeof(double);
    if (rows < 2 || b[1].view.len != b[0].view.len || b[3].view.len != m * nc * (Py_ssize_t)sizeof(double) ||
        tx >= nc) {
        release(b, 4);
        PyErr_SetString(PyExc_ValueError, "hermite: expected y, dy (n+1 x ncoord), phase (m,) and out (m x ncoord)");
        return NULL;
    }
    const double *y = b[0].view.buf, *dy = b[1].view.buf, *phase = b[2].view.buf;
    double *out = b[3].view.buf;
    const Py_ssize_t n = rows - 1;
    const double h = 1.0 / (double)n;
    for (Py_ssize_t r = 0; r < m; r++) {
        double mod = fmod(phase[r], 1.0); /* numpy's floor-mod */
        if (mod != 0.0) {
            if (mod < 0.0) mod += 1.0;
        } else {
            mod = copysign(0.0, 1.0);
        }
        const double s = mod * (double)n;
        Py_ssize_t i = (Py_ssize_t)s;
        if (i > n - 1) i = n - 1;
        const double t = s - (double)i, t2 = t * t, t3 = t * t * t;
        const double a0 = 2.0 * t3 - 3.0 * t2 + 1.0, a1 = (t3 - 2.0 * t2 + t) * h;
        const double a2 = -2.0 * t3 + 3.0 * t2, a3 = (t3 - t2) * h;
        const double *y0 = y + i * nc, *y1 = y0 + nc, *d0 = dy + i * nc, *d1 = d0 + nc;
        double *o = out + r * nc;
        for (Py_ssize_t j = 0; j < nc; j++) o[j] = a0 * y0[j] + a1 * d0[j] + a2 * y1[j] + a3 * d1[j];
        if (tx >= 0) o[tx] += stride * phase[r];
    }
    release(b, 4);
    Py_RETURN_NONE;
}

/* configure(layout): the offsets of gaitpredict.sim.layout.KERNEL_LAYOUT (LAYOUT_N integers);
 * every observation part must fit in the observation, the joints after the free joint's columns. */
static PyObject *configure(PyObject *self, PyObject *args) {
    PyObject *seq;
    if (!PyArg_ParseTuple(args, "O!", &PyTuple_Type, &seq)) return NULL;
    if (PyTuple_GET_SIZE(seq) != LAYOUT_N) {
        PyErr_Format(PyExc_ValueError, "configure: expected %d offsets, found %zd", LAYOUT_N, PyTuple_GET_SIZE(seq));
        return NULL;
    }
    Py_ssize_t v[LAYOUT_N];
    for (int i = 0; i < LAYOUT_N; i++) {
        v[i] = PyLong_AsSsize_t(PyTuple_GET_ITEM(seq, i));
        if (v[i] == -1 && PyErr_Occurred()) return NULL;
        if (v[i] < 0) {
            PyErr_Format(PyExc_ValueError, "configure: offset %d is negative", i);
            return NULL;
        }
    }
    for (int i = 0; i < OBS_SIZE; i++)
        if (v[i] + PART_WIDTH[i] > v[OBS_SIZE]) {
            PyErr_Format(PyExc_ValueError, "configure: observation part %d does not fit in %zd values", i, v[OBS_SIZE]);
            return NULL;
        }
    if (v[QPOS_JOINTS] < 7 || v[QVEL_JOINTS] < 6 || v[SENS_LEGS] < v[SENS_FALL_START]) {
        PyErr_SetString(PyExc_ValueError, "configure: joints before the free joint's columns, or sensors out of order");
        return NULL;
    }
    memcpy(L, v, sizeof L);
    configured = 1;
    Py_RETURN_NONE;
}

/* layout() -> the offsets in use (a tuple as configure takes it). */
static PyObject *layout(PyObject *self, PyObject *args) {
    if (!check_configured()) return NULL;
    PyObject *t = PyTuple_New(LAYOUT_N);
    if (!t) return NULL;
    for (int i = 0; i < LAYOUT_N; i++) {
        PyObject *x = PyLong_FromSsize_t(L[i]);
        if (!x) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, x);
    }
    return t;
}


/* Physics steps of one control interval on one MjData, called straight into MuJoCo's library (the
 * one the mujoco package loaded, bound by bind_mujoco): per step the servo targets into d->ctrl
 * (Simulator.controls: the reference target plus the correction, ramped from the held one when
 * rest is given, in numpy's order of operations), mj_step, then the full physics state and the
 * sensors into the logs. A correction that is not finite steps nothing and returns False. The same calls as
 * mujoco.rollout makes (so the same bits), without its per-call setup, which costs more than the
 * 16 steps' own arithmetic. A MuJoCo error inside mj_step comes back here through MuJoCo's
 * thread-local log handler and a longjmp (as the mujoco package's own bindings catch it) and is
 * raised as a RuntimeError; the MjData is then left as MuJoCo's error found it. Warnings and other
 * messages go on to the handler that had them before. */
typedef struct {  /* MuJoCo's mjLogMessage (mjtype.h), as far as the handler reads it */
    int level, topic;
    char subject[1024];
} log_message_t;
typedef void (*log_handler_t)(const log_message_t *);
static void (*mj_step_fn)(const void *, void *);
static void (*mj_getState_fn)(const void *, const void *, double *, int);
static int (*mj_stateSize_fn)(const void *, int);
static log_handler_t (*set_tls_log_handler_fn)(log_handler_t);
static log_handler_t (*global_log_handler_fn)(void);
static _Thread_local jmp_buf step_error_jmp;
static _Thread_local char step_error_msg[1024];
static _Thread_local log_handler_t step_forward;
#define MJ_LOG_ERROR 3 /* mjLOG_ERROR */

static void step_log_handler(const log_message_t *msg) {
    if (msg->level != MJ_LOG_ERROR) {
        if (step_forward) step_forward(msg);
        return;
    }
    snprintf(step_error_msg, sizeof step_error_msg, "%s", msg->subject);
    longjmp(step_error_jmp, 1);
}

static PyObject *bind_mujoco(PyObject *self, PyObject *args) {
    const char *path;
    if (!PyArg_ParseTuple(args, "s", &path)) return NULL;
    void *lib = dlopen(path, RTLD_NOW | RTLD_NOLOAD); /* only the library already loaded */
    if (!lib) return PyErr_Format(PyExc_OSError, "%s: not loaded (%s)", path, dlerror());
    *(void **)&mj_step_fn = dlsym(lib, "mj_step");
    *(void **)&mj_getState_fn = dlsym(lib, "mj_getState");
    *(void **)&mj_stateSize_fn = dlsym(lib, "mj_stateSize");
    *(void **)&set_tls_log_handler_fn = dlsym(lib, "_mjPRIVATE_setTlsLogHandler");
    *(void **)&global_log_handler_fn = dlsym(lib, "_mjPRIVATE_getGlobalLogHandler");
    if (!mj_step_fn || !mj_getState_fn || !mj_stateSize_fn || !set_tls_log_handler_fn || !global_log_handler_fn) {
        mj_step_fn = NULL;
        return PyErr_Format(PyExc_OSError, "%s: mj_step, mj_getState, mj_stateSize or the thread-local log handler "
                            "not found", path);
    }
    Py_RETURN_NONE;
}

static PyObject *step_interval(PyObject *self, PyObject *args) {
    unsigned long long m_addr, d_addr;
    PyObject *o_ctrl, *o_sensordata, *o_targets, *o_corr, *o_held, *o_rest, *o_state, *o_sens;
    int sig;
    if (!PyArg_ParseTuple(args, "KKOOOOOOOOi", &m_addr, &d_addr, &o_ctrl, &o_sensordata, &o_targets, &o_corr, &o_held,
                          &o_rest, &o_state, &o_sens, &sig))
        return NULL;
    if (!mj_step_fn) return PyErr_Format(PyExc_RuntimeError, "step_interval: MuJoCo not bound (bind_mujoco)");
    buf_t b[8] = {0};
    int ramp = o_rest != Py_None;
    if (borrow(o_ctrl, &b[0], "d", -1, 1, "ctrl") || borrow(o_sensordata, &b[1], "d", -1, 0, "sensordata") ||
        borrow(o_targets, &b[2], "d", -1, 0, "targets") || borrow(o_state, &b[3], "d", -1, 1, "state") ||
        borrow(o_sens, &b[4], "d", -1, 1, "sens") || borrow(o_corr, &b[5], "d", b[0].view.len / 8, 0, "correction") ||
        borrow(o_held, &b[6], "d", b[0].view.len / 8, 1, "held")) {
        release(b, 7);
        return NULL;
    }
    const void *m = (const void *)(uintptr_t)m_addr;
    void *d = (void *)(uintptr_t)d_addr;
    Py_ssize_t nu = b[0].view.len / 8, ns = b[1].view.len / 8, nx = mj_stateSize_fn(m, sig);
    Py_ssize_t sub = nx ? b[3].view.len / 8 / nx : 0;
    if (!sub || nx * sub * 8 != b[3].view.len || sub * nu * 8 != b[2].view.len || sub * ns * 8 != b[4].view.len) {
        release(b, 7);
        return PyErr_Format(PyExc_ValueError, "step_interval: a state log of whole steps (%zd values each), and "
                            "targets and a sensor log of as many steps expected", nx);
    }
    if (ramp && borrow(o_rest, &b[7], "d", sub, 0, "rest")) {
        release(b, 8);
        return NULL;
    }
    const double *corr = b[5].view.buf, *rest = ramp ? b[7].view.buf : NULL;
    double *held = b[6].view.buf, sum = 0.0;
    for (Py_ssize_t j = 0; j < nu; j++) sum += corr[j];
    if (!isfinite(sum)) {
        release(b, 8);
        Py_RETURN_FALSE;
    }
    double *ctrl = b[0].view.buf, *state = b[3].view.buf, *sens = b[4].view.buf;
    const double *sensordata = b[1].view.buf, *targets = b[2].view.buf;
    int failed = 0;
    Py_BEGIN_ALLOW_THREADS
    log_handler_t previous = set_tls_log_handler_fn(step_log_handler);
    step_forward = previous ? previous : global_log_handler_fn(); /* warnings go where they went */
    if (setjmp(step_error_jmp) == 0) {
        for (Py_ssize_t s = 0; s < sub; s++) {
            const double *t = targets + s * nu;
            if (ramp)
                for (Py_ssize_t j = 0; j < nu; j++) ctrl[j] = (t[j] + corr[j]) + rest[s] * (held[j] - corr[j]);
            else
                for (Py_ssize_t j = 0; j < nu; j++) ctrl[j] = t[j] + corr[j];
            mj_step_fn(m, d);
            mj_getState_fn(m, d, state + s * nx, sig);
            memcpy(sens + s * ns, sensordata, ns * sizeof(double));
        }
    } else {
        failed = 1;
    }
    set_tls_log_handler_fn(previous);
    Py_END_ALLOW_THREADS
    if (ramp) memcpy(held, corr, nu * sizeof(double));
    release(b, 8);
    if (failed) return PyErr_Format(PyExc_RuntimeError, "MuJoCo: %s", step_error_msg);
    Py_RETURN_TRUE;
}

static PyMethodDef methods[] = {
    {"configure", configure, METH_VARARGS, "Set the observation and sensor offsets (gaitpredict.sim.layout)."},
    {"layout", layout, METH_NOARGS, "The offsets in use."},
    {"observation", observation, METH_VARARGS, "Policy observation of the current state into out."},
    {"observation_rows", observation_rows, METH_VARARGS, "Policy observations of a batch's simulations into out (n x obs size)."},
    {"mlp", mlp, METH_VARARGS, "Deterministic MLP policy action of one observation into out."},
    {"hermite", hermite, METH_VARARGS, "Cubic Hermite interpolation of a periodic curve table."},
    {"quiet_intervals", quiet_intervals, METH_VARARGS, "Which simulations' last interval has no gait event to look at."},
    {"scan_block", scan_block, METH_VARARGS, "Foot contact changes in a block of control intervals, and whether "
                                              "anything else may have happened."},
    {"bind_mujoco", bind_mujoco, METH_VARARGS, "Bind mj_step and mj_getState of MuJoCo's library (its path)."},
    {"step_interval", step_interval, METH_VARARGS, "Physics steps of one control interval on an MjData, logged."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_native", "Compiled control-interval kernels.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__native(void) { return PyModule_Create(&module); }
