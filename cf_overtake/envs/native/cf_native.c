/* Batched physics of the CfOvertake-v0 ego drone: the MuJoCo scene's model, compiled.
 *
 * One world is a free rigid body (centre of mass at its origin, principal axes along
 * it) under four rotor forces along body z at the rotor positions, their reaction
 * torques about body z, gravity and an optional world force and torque at the centre
 * of mass (the env's downwash). Rotor i's force is gain_i * ctrl_i, or gain_i * act_i
 * behind the first-order motor lag act' = (ctrl - act) / tau (MuJoCo's filterexact);
 * ctrl_i = (Omega_i / U_max)^2 in [0, 1]. In attitude mode the onboard PID cascade of
 * cf_overtake/envs/attitude_controller.py runs at every substep and writes ctrl, with
 * its state and constants in a row laid out as attitude_native.USERDATA_LAYOUT
 * (cf_native_layout.h, written by build.py from that layout).
 *
 * Integrators:
 *  - CFN_EULER: MuJoCo's semi-implicit Euler in MuJoCo's coordinates (qpos = p, q;
 *    qvel = world linear velocity, body angular velocity): velocities advance with the
 *    accelerations at the start of the substep, then positions with the new
 *    velocities, the quaternion through the exponential map (mju_quatIntegrate).
 *  - CFN_RK4: classical RK4 of the report's 13-state ODE (body-frame velocity), the
 *    rotor forces held over the substep (cf_overtake.dynamics.rk4_step).
 *
 * Every array is read through a strided view (pointer, world stride, element stride,
 * in doubles), so NumPy buffers, MuJoCo state rows and broadcast parameters (world
 * stride 0) are used in place. Worlds are split into contiguous blocks over a pool of
 * pthreads; the caller's thread runs the first block.
 *
 * Compiled with -ffp-contract=off, so an expression rounds as written.
 */
#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

#include "cf_native_layout.h"
#include "cf_native.h"

static const double MINVAL = 1e-15; /* mjMINVAL */

/* ------------------------------------------------------------------ attitude loop */
static const double RAD2DEG = 180.0 / 3.14159265358979323846;
static const double DEG2RAD = 3.14159265358979323846 / 180.0;

static double wrap_deg(double a) { return a - 360.0 * floor((a + 180.0) / 360.0); }
static double clip(double x, double lo, double hi) { return cfn_min(cfn_max(x, lo), hi); }

/* attitude_native's cf_attitude_control, expression for expression; rotor speeds of
 * this substep are added to RPM_SUM, the motor controls written to ctrl. */
static void attitude_control(double* u, const double q[4], const double w[3], double ctrl[4]) {
  const double dt = u[DT_S];
  double qw = q[0], qx = q[1], qy = q[2], qz = q[3];
  double e[3];
  e[0] = atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy)) * RAD2DEG;
  e[1] = asin(clip(2 * (qw * qy - qx * qz), -1.0, 1.0)) * RAD2DEG;
  e[2] = atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)) * RAD2DEG;

  double thrust_cmd = u[COMMAND + 3] * u[THRUST_CMD_MAX] / u[FOUR_MOTOR_THRUST_MAX_N];
  if (thrust_cmd < u[CMD_MIN_ACTIVE]) { /* motors off, PIDs reset, yaw held */
    for (int k = ATT_INTEGRAL; k < LPF_Z2 + 3; k++) u[k] = 0.0;
    u[YAW_SETPOINT_DEG] = (e[2] * DEG2RAD) * RAD2DEG;
    for (int i = 0; i < 4; i++) ctrl[i] = 0.0;
    return;
  }

  u[YAW_SETPOINT_DEG] = wrap_deg(u[YAW_SETPOINT_DEG] + (u[COMMAND + 2] * RAD2DEG) * dt);
  double err[3], rate_sp[3], rate_err[3], torque[3];
  err[0] = u[COMMAND + 0] * RAD2DEG - e[0];
  err[1] = u[COMMAND + 1] * RAD2DEG - e[1];
  err[2] = wrap_deg(u[YAW_SETPOINT_DEG] - e[2]);

  for (int i = 0; i < 3; i++) { /* attitude PID (no derivative filter) */
    double deriv = (err[i] - u[ATT_PREV_ERROR + i]) / dt;
    double lim = u[ATT_ILIM + i];
    u[ATT_INTEGRAL + i] = clip(u[ATT_INTEGRAL + i] + err[i] * dt, -lim, lim);
    u[ATT_PREV_ERROR + i] = err[i];
    rate_sp[i] = u[ATT_KP + i] * err[i] + u[ATT_KI + i] * u[ATT_INTEGRAL + i]
                 + u[ATT_KD + i] * deriv;
  }
  for (int i = 0; i < 3; i++) { /* rate PID, derivative through lpf2p */
    rate_err[i] = rate_sp[i] - w[i] * RAD2DEG;
    double deriv = (rate_err[i] - u[RATE_PREV_ERROR + i]) / dt;
    if (u[LPF_ON] != 0.0) {
      double z1 = u[LPF_Z1 + i], z2 = u[LPF_Z2 + i];
      double z0 = deriv - z1 * u[LPF_A1] - z2 * u[LPF_A2];
      deriv = u[LPF_B0] * (z0 + 2.0 * z1 + z2);
      u[LPF_Z2 + i] = z1;
      u[LPF_Z1 + i] = z0;
    }
    double lim = u[RATE_ILIM + i];
    u[RATE_INTEGRAL + i] = clip(u[RATE_INTEGRAL + i] + rate_err[i] * dt, -lim, lim);
    u[RATE_PREV_ERROR + i] = rate_err[i];
    double out = u[RATE_KP + i] * rate_err[i] + u[RATE_KI + i] * u[RATE_INTEGRAL + i]
                 + u[RATE_KD + i] * deriv;
    torque[i] = clip(out, -32767.0, 32767.0);
  }

  double thrust[4], top = -INFINITY;
  for (int i = 0; i < 4; i++) { /* power distribution */
    const double* mix = u + MIX + 3 * i;
    thrust[i] = (thrust_cmd + (mix[0] * torque[0] + mix[1] * torque[1] + mix[2] * torque[2]))
                * u[NEWTON_PER_CMD];
    if (thrust[i] > top) top = thrust[i];
  }
  double excess = top - u[ROTOR_THRUST_MAX_N];
  for (int i = 0; i < 4; i++) {
    double f = excess > 0 ? thrust[i] - excess : thrust[i];
    f = cfn_max(f, 0.0);
    double rpm = sqrt(f / u[CT]);
    double r = rpm / u[RPM_MAX];
    ctrl[i] = r * r;
    u[RPM_SUM + i] += rpm;
  }
}

/* ------------------------------------------------------------------ rigid body */
/* mju_quat2Mat: body -> world rotation of a unit quaternion, row-major */
static void quat2mat(double R[9], const double q[4]) {
  if (q[0] == 1 && q[1] == 0 && q[2] == 0 && q[3] == 0) {
    R[0] = R[4] = R[8] = 1;
    R[1] = R[2] = R[3] = R[5] = R[6] = R[7] = 0;
    return;
  }
  const double q00 = q[0] * q[0], q01 = q[0] * q[1], q02 = q[0] * q[2], q03 = q[0] * q[3];
  const double q11 = q[1] * q[1], q12 = q[1] * q[2], q13 = q[1] * q[3];
  const double q22 = q[2] * q[2], q23 = q[2] * q[3], q33 = q[3] * q[3];
  R[0] = q00 + q11 - q22 - q33;
  R[4] = q00 - q11 + q22 - q33;
  R[8] = q00 - q11 - q22 + q33;
  R[1] = 2 * (q12 - q03);
  R[2] = 2 * (q13 + q02);
  R[3] = 2 * (q12 + q03);
  R[5] = 2 * (q23 - q01);
  R[6] = 2 * (q13 - q02);
  R[7] = 2 * (q23 + q01);
}

/* mju_normalize4 (into out; in may equal out) */
static void normalize4(double out[4], const double in[4]) {
  double s = in[0] * in[0] + in[1] * in[1] + in[2] * in[2] + in[3] * in[3];
  if (fabs(s - 1) < MINVAL) { /* then |sqrt(s) - 1| < 6.2e-16 < MINVAL: left as is, */
    if (out != in)            /* as below, without the square root (the common case) */
      for (int k = 0; k < 4; k++) out[k] = in[k];
    return;
  }
  double n = sqrt(s);
  if (n < MINVAL) {
    out[0] = 1; out[1] = out[2] = out[3] = 0;
  } else if (fabs(n - 1) > MINVAL) {
    double inv = 1 / n;
    for (int k = 0; k < 4; k++) out[k] = in[k] * inv;
  } else if (out != in) {
    for (int k = 0; k < 4; k++) out[k] = in[k];
  }
}

/* mju_quatIntegrate: q <- normalize(q) * exp(w h / 2) */
static void quat_integrate(double q[4], const double w[3], double h) {
  double axis[3] = {w[0], w[1], w[2]};
  double n = sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
  if (n < MINVAL) {
    axis[0] = 1; axis[1] = axis[2] = 0;
  } else if (fabs(n - 1) > MINVAL) {
    double inv = 1 / n;
    axis[0] *= inv; axis[1] *= inv; axis[2] *= inv;
  }
  double angle = h * n, r[4];
  if (angle == 0) {
    r[0] = 1; r[1] = r[2] = r[3] = 0;
  } else {
    double s = sin(angle * 0.5);
    r[0] = cos(angle * 0.5);
    r[1] = axis[0] * s; r[2] = axis[1] * s; r[3] = axis[2] * s;
  }
  double a[4];
  normalize4(a, q);
  q[0] = a[0] * r[0] - a[1] * r[1] - a[2] * r[2] - a[3] * r[3];
  q[1] = a[0] * r[1] + a[1] * r[0] + a[2] * r[3] - a[3] * r[2];
  q[2] = a[0] * r[2] - a[1] * r[3] + a[2] * r[0] + a[3] * r[1];
  q[3] = a[0] * r[3] + a[1] * r[2] - a[2] * r[1] + a[3] * r[0];
}

typedef struct { /* one world's constants over a control step */
  double m, I[3], g[3], rx[4], ry[4], gain[4], yaw[4], lag[4], tau[4];
  double fext[3], text[3];
  int has_lag, has_ext;
} world_params;

/* body force along z (N) and body moment (N m) of the rotor forces f (N) */
static void rotor_wrench(const world_params* P, const double f[4], double* F, double M[3]) {
  *F = f[0] + f[1] + f[2] + f[3];
  M[0] = P->ry[0] * f[0] + P->ry[1] * f[1] + P->ry[2] * f[2] + P->ry[3] * f[3];
  M[1] = -(P->rx[0] * f[0] + P->rx[1] * f[1] + P->rx[2] * f[2] + P->rx[3] * f[3]);
  M[2] = P->yaw[0] * f[0] + P->yaw[1] * f[1] + P->yaw[2] * f[2] + P->yaw[3] * f[3];
}

/* the report's ODE (dynamics.state_derivative) in x = (p, q, v_body, w), plus the
 * external world force (N) and torque (N m) */
static void ode(const world_params* P, const double x[13], double F, const double M[3],
                double xd[13]) {
  const double *q = x + 3, *v = x + 7, *w = x + 10;
  double S[9];
  double qw = q[0], qx = q[1], qy = q[2], qz = q[3];
  S[0] = 1 - 2 * (qy * qy + qz * qz); S[1] = 2 * (qx * qy - qw * qz); S[2] = 2 * (qx * qz + qw * qy);
  S[3] = 2 * (qx * qy + qw * qz); S[4] = 1 - 2 * (qx * qx + qz * qz); S[5] = 2 * (qy * qz - qw * qx);
  S[6] = 2 * (qx * qz - qw * qy); S[7] = 2 * (qy * qz + qw * qx); S[8] = 1 - 2 * (qx * qx + qy * qy);
  for (int i = 0; i < 3; i++) xd[i] = S[3 * i] * v[0] + S[3 * i + 1] * v[1] + S[3 * i + 2] * v[2];
  xd[3] = 0.5 * (-qx * w[0] - qy * w[1] - qz * w[2]);
  xd[4] = 0.5 * (qw * w[0] + qy * w[2] - qz * w[1]);
  xd[5] = 0.5 * (qw * w[1] - qx * w[2] + qz * w[0]);
  xd[6] = 0.5 * (qw * w[2] + qx * w[1] - qy * w[0]);
  double a[3] = {P->g[0], P->g[1], P->g[2]}; /* world acceleration of gravity and f_ext */
  double Mb[3] = {M[0], M[1], M[2]};
  if (P->has_ext) {
    for (int i = 0; i < 3; i++) a[i] += P->fext[i] / P->m;
    for (int i = 0; i < 3; i++) Mb[i] += S[i] * P->text[0] + S[3 + i] * P->text[1] + S[6 + i] * P->text[2];
  }
  double ab[3]; /* S^T a */
  for (int i = 0; i < 3; i++) ab[i] = S[i] * a[0] + S[3 + i] * a[1] + S[6 + i] * a[2];
  xd[7] = ab[0] - (w[1] * v[2] - w[2] * v[1]);
  xd[8] = ab[1] - (w[2] * v[0] - w[0] * v[2]);
  xd[9] = F / P->m + ab[2] - (w[0] * v[1] - w[1] * v[0]);
  double Jw[3] = {P->I[0] * w[0], P->I[1] * w[1], P->I[2] * w[2]};
  xd[10] = (Mb[0] - (w[1] * Jw[2] - w[2] * Jw[1])) / P->I[0];
  xd[11] = (Mb[1] - (w[2] * Jw[0] - w[0] * Jw[2])) / P->I[1];
  xd[12] = (Mb[2] - (w[0] * Jw[1] - w[1] * Jw[0])) / P->I[2];
}

static void load_params(const cfn_config* c, long w, world_params* P) {
  P->m = AT(c->mass, w, 0);
  for (int k = 0; k < 3; k++) {
    P->I[k] = AT(c->inertia, w, k);
    P->g[k] = AT(c->gravity, w, k);
  }
  for (int k = 0; k < 4; k++) {
    P->rx[k] = AT(c->rotor_x, w, k);
    P->ry[k] = AT(c->rotor_y, w, k);
    P->gain[k] = AT(c->gain, w, k);
    P->yaw[k] = AT(c->yaw, w, k);
  }
  P->has_lag = c->act.p != NULL;
  if (P->has_lag) {
    for (int k = 0; k < 4; k++) { /* MuJoCo's filterexact: act += tau (1 - e^(-h/tau)) act' */
      double tau = cfn_max(AT(c->tau, w, k), MINVAL);
      P->tau[k] = tau;
      P->lag[k] = tau * (1 - exp(-c->dt / tau));
    }
  }
  P->has_ext = 0;
  if (c->xfrc.p != NULL) {
    for (int k = 0; k < 3; k++) {
      P->fext[k] = AT(c->xfrc, w, k);
      P->text[k] = AT(c->xfrc, w, 3 + k);
      if (P->fext[k] != 0 || P->text[k] != 0) P->has_ext = 1;
    }
  }
}

void cfn_step_world(const cfn_config* c, long w, int nstep) {
  world_params P;
  load_params(c, w, &P);
  const double h = c->dt;
  double qpos[7], qvel[6], ctrl[4], act[4];
  for (int k = 0; k < 7; k++) qpos[k] = AT(c->qpos, w, k);
  for (int k = 0; k < 6; k++) qvel[k] = AT(c->qvel, w, k);
  for (int k = 0; k < 4; k++) {
    ctrl[k] = AT(c->ctrl, w, k);
    act[k] = P.has_lag ? AT(c->act, w, k) : 0.0;
  }
  double* ud = NULL;
  if (c->mode == CFN_ATTITUDE) {
    ud = &AT(c->userdata, w, 0);
    if (ud[FLAG] != ACTIVE) ud = NULL; /* as the MuJoCo callback: only armed rows */
  }
  for (int s = 0; s < nstep; s++) {
    if (ud != NULL) attitude_control(ud, qpos + 3, qvel + 3, ctrl);
    double f[4];
    for (int k = 0; k < 4; k++) {
      double u = clip(ctrl[k], 0.0, 1.0); /* the actuators' ctrlrange */
      f[k] = P.gain[k] * (P.has_lag ? act[k] : u);
      if (P.has_lag) act[k] = act[k] + P.lag[k] * ((u - act[k]) / P.tau[k]);
    }
    double F, M[3];
    rotor_wrench(&P, f, &F, M);
    if (c->integrator == CFN_EULER) {
      double qn[4], R[9];
      normalize4(qn, qpos + 3);
      quat2mat(R, qn);
      double a[3], Mb[3] = {M[0], M[1], M[2]};
      for (int i = 0; i < 3; i++) a[i] = R[3 * i + 2] * F / P.m + P.g[i];
      if (P.has_ext) {
        for (int i = 0; i < 3; i++) a[i] += P.fext[i] / P.m;
        for (int i = 0; i < 3; i++) Mb[i] += R[i] * P.text[0] + R[3 + i] * P.text[1] + R[6 + i] * P.text[2];
      }
      const double* om = qvel + 3;
      double Jw[3] = {P.I[0] * om[0], P.I[1] * om[1], P.I[2] * om[2]};
      double alpha[3];
      alpha[0] = (Mb[0] - (om[1] * Jw[2] - om[2] * Jw[1])) / P.I[0];
      alpha[1] = (Mb[1] - (om[2] * Jw[0] - om[0] * Jw[2])) / P.I[1];
      alpha[2] = (Mb[2] - (om[0] * Jw[1] - om[1] * Jw[0])) / P.I[2];
      for (int i = 0; i < 3; i++) {
        qvel[i] += h * a[i];
        qvel[3 + i] += h * alpha[i];
      }
      for (int i = 0; i < 3; i++) qpos[i] += h * qvel[i];
      quat_integrate(qpos + 3, qvel + 3, h);
    } else { /* RK4 of the report's ODE, in body velocity */
      double x[13], R[9], k1[13], k2[13], k3[13], k4[13], y[13];
      for (int i = 0; i < 7; i++) x[i] = qpos[i];
      quat2mat(R, x + 3);
      for (int i = 0; i < 3; i++) /* world -> body velocity */
        x[7 + i] = R[i] * qvel[0] + R[3 + i] * qvel[1] + R[6 + i] * qvel[2];
      for (int i = 0; i < 3; i++) x[10 + i] = qvel[3 + i];
      ode(&P, x, F, M, k1);
      for (int i = 0; i < 13; i++) y[i] = x[i] + h / 2 * k1[i];
      ode(&P, y, F, M, k2);
      for (int i = 0; i < 13; i++) y[i] = x[i] + h / 2 * k2[i];
      ode(&P, y, F, M, k3);
      for (int i = 0; i < 13; i++) y[i] = x[i] + h * k3[i];
      ode(&P, y, F, M, k4);
      for (int i = 0; i < 13; i++) x[i] = x[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
      normalize4(x + 3, x + 3);
      quat2mat(R, x + 3);
      for (int i = 0; i < 7; i++) qpos[i] = x[i];
      for (int i = 0; i < 3; i++) /* body -> world velocity */
        qvel[i] = R[3 * i] * x[7] + R[3 * i + 1] * x[8] + R[3 * i + 2] * x[9];
      for (int i = 0; i < 3; i++) qvel[3 + i] = x[10 + i];
    }
  }
  for (int k = 0; k < 7; k++) AT(c->qpos, w, k) = qpos[k];
  for (int k = 0; k < 6; k++) AT(c->qvel, w, k) = qvel[k];
  for (int k = 0; k < 4; k++) {
    AT(c->ctrl, w, k) = ctrl[k];
    if (P.has_lag) AT(c->act, w, k) = act[k];
  }
  if (c->time.p != NULL) AT(c->time, w, 0) += nstep * h;
}

typedef struct {
  const cfn_config* cfg;
  int nstep;
} physics_job;

static void physics_block(void* ctx, long w0, long w1) {
  const physics_job* j = (const physics_job*)ctx;
  for (long w = w0; w < w1; w++) cfn_step_world(j->cfg, w, j->nstep);
}

/* ------------------------------------------------------------------ thread pool */
typedef struct {
  cfn_sim* sim;
  int id;
  pthread_t thread;
} cfn_worker;

struct cfn_sim {
  cfn_config cfg;
  int n_threads;  /* including the caller's */
  int min_block;  /* fewest worlds worth a thread of their own */
  cfn_worker* workers;
  pthread_mutex_t mu;
  pthread_cond_t go, done;
  unsigned long generation;
  int pending, stop, parts;
  long n_job; /* worlds of the job in flight */
  cfn_job job;
  void* ctx;
};

static void block_of(long n, int parts, int part, long* w0, long* w1) {
  *w0 = n * part / parts;
  *w1 = n * (part + 1) / parts;
}

static void* worker_main(void* arg) {
  cfn_worker* me = (cfn_worker*)arg;
  cfn_sim* s = me->sim;
  unsigned long seen = 0;
  for (;;) {
    pthread_mutex_lock(&s->mu);
    while (s->generation == seen && !s->stop) pthread_cond_wait(&s->go, &s->mu);
    if (s->stop) {
      pthread_mutex_unlock(&s->mu);
      return NULL;
    }
    seen = s->generation;
    int part = me->id, parts = s->parts;
    long n = s->n_job;
    cfn_job job = s->job;
    void* ctx = s->ctx;
    pthread_mutex_unlock(&s->mu);
    if (part < parts) {
      long w0, w1;
      block_of(n, parts, part, &w0, &w1);
      job(ctx, w0, w1);
    }
    pthread_mutex_lock(&s->mu);
    if (--s->pending == 0) pthread_cond_signal(&s->done);
    pthread_mutex_unlock(&s->mu);
  }
}

void cfn_destroy(cfn_sim* s);

cfn_sim* cfn_create(const cfn_config* cfg, int n_threads, int min_block) {
  cfn_sim* s = (cfn_sim*)calloc(1, sizeof(cfn_sim));
  if (s == NULL) return NULL;
  s->cfg = *cfg;
  s->n_threads = n_threads < 1 ? 1 : n_threads;
  s->min_block = min_block < 1 ? 1 : min_block;
  pthread_mutex_init(&s->mu, NULL);
  pthread_cond_init(&s->go, NULL);
  pthread_cond_init(&s->done, NULL);
  if (s->n_threads > 1) {
    s->workers = (cfn_worker*)calloc((size_t)s->n_threads, sizeof(cfn_worker));
    if (s->workers == NULL) {
      cfn_destroy(s);
      return NULL;
    }
    for (int i = 1; i < s->n_threads; i++) {
      s->workers[i].sim = s;
      s->workers[i].id = i;
      if (pthread_create(&s->workers[i].thread, NULL, worker_main, &s->workers[i]) != 0) {
        s->n_threads = i; /* the ones started are joined by destroy */
        cfn_destroy(s);
        return NULL;
      }
    }
  }
  return s;
}

void cfn_configure(cfn_sim* s, const cfn_config* cfg) { s->cfg = *cfg; }

static int parts_for(const cfn_sim* s, long n_worlds) {
  long by_size = n_worlds / s->min_block;
  if (by_size < 1) by_size = 1;
  return (int)(by_size < s->n_threads ? by_size : s->n_threads);
}

int cfn_threads_used(const cfn_sim* s) { return parts_for(s, s->cfg.n_worlds); }

void cfn_run(cfn_sim* s, long n_worlds, cfn_job job, void* ctx) {
  int parts = s == NULL ? 1 : parts_for(s, n_worlds);
  if (parts <= 1) {
    job(ctx, 0, n_worlds);
    return;
  }
  pthread_mutex_lock(&s->mu);
  s->parts = parts;
  s->n_job = n_worlds;
  s->job = job;
  s->ctx = ctx;
  s->pending = s->n_threads - 1;
  s->generation++;
  pthread_cond_broadcast(&s->go);
  pthread_mutex_unlock(&s->mu);
  long w0, w1;
  block_of(n_worlds, parts, 0, &w0, &w1);
  job(ctx, w0, w1);
  pthread_mutex_lock(&s->mu);
  while (s->pending > 0) pthread_cond_wait(&s->done, &s->mu);
  pthread_mutex_unlock(&s->mu);
}

void cfn_step(cfn_sim* s, int nstep) {
  physics_job j = {&s->cfg, nstep};
  cfn_run(s, s->cfg.n_worlds, physics_block, &j);
}

/* the configuration s steps (cf_env.c steps the same worlds) */
const cfn_config* cfn_config_of(const cfn_sim* s) { return &s->cfg; }

void cfn_destroy(cfn_sim* s) {
  if (s == NULL) return;
  if (s->workers != NULL) {
    pthread_mutex_lock(&s->mu);
    s->stop = 1;
    pthread_cond_broadcast(&s->go);
    pthread_mutex_unlock(&s->mu);
    for (int i = 1; i < s->n_threads; i++) pthread_join(s->workers[i].thread, NULL);
    free(s->workers);
  }
  pthread_mutex_destroy(&s->mu);
  pthread_cond_destroy(&s->go);
  pthread_cond_destroy(&s->done);
  free(s);
}

int cfn_config_size(void) { return (int)sizeof(cfn_config); }
