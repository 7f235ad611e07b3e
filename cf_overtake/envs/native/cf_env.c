/* The batched CfOvertake-v0 env step around the physics, compiled: the compiled form of
 * the env core that cf_overtake/envs/core.py (ego_state, rotate_scalars, positive_w),
 * events.py (EventDetector.detect without the shape checks), rewards.py (reward_terms)
 * and observation.py (build_observation) define, over all worlds, expression for
 * expression in the same order (compiled with -ffp-contract=off, so each rounds as the
 * NumPy does). tests/test_env_kernel.py pins it to those functions on random states of
 * both control modes; tests/test_vector_env.py pins world i to the single env.
 *
 * Per world and control step:
 *  before the physics: the action delay ring and a late command (the draw is the
 *    caller's), the previous action, the battery sag of the rotor gains, the action
 *    map (rotor controls u^2, or the attitude command into the userdata row);
 *  the physics: cf_native.c's substeps (CFE_ALL), or another engine's between a
 *    CFE_BEFORE and a CFE_AFTER call (MuJoCo's batch);
 *  after it: the step counter, the obstacle's kinematic path (into its mocap row), the
 *    ego 13-state, the events that are geometry (separation, distance to the target,
 *    bounds, floor z <= 0, the success hold), the reward terms, the observation
 *    (float32), the end of the episode (terminated, truncated); worlds whose shapes
 *    may touch the other drone's (bounding spheres overlap) are flagged for the
 *    caller's MuJoCo contact check, after which cfe_finish re-derives their rewards
 *    and ends. The floor is a plane and the ego's shape a cylinder, so a floor contact
 *    is decided here from the height of the cylinder's lowest point (MuJoCo's
 *    plane-cylinder distance, tests/test_env_kernel.py), MuJoCo's check kept within
 *    floor_band of 0.
 * A world whose state is not finite has diverged: it is out of bounds (a crash), its
 * stage-cost terms are 0 and the non-finite entries of its observation 0.
 *
 * The outputs are column-major blocks (column k of world w at [k * n + w]) laid out as
 * step_layout.py says (cf_native_layout.h, generated from it).
 */
#include <math.h>
#include <stddef.h>

#include "cf_native_layout.h"
#include "cf_native.h"

enum { CFE_ALL = 0, CFE_BEFORE = 1, CFE_AFTER = 2 };

typedef struct {
  int n_worlds;
  int mode; /* CFN_ROTOR_SPEEDS or CFN_ATTITUDE */
  int n_substeps;
  int ring_size; /* the action ring's slots: longest delay + 1 */
  int hold_steps;
  int terminate_on_success;
  int has_sag;
  long max_episode_steps;
  double control_dt, rpm_max, hover_rpm, thrust_max_n, max_tilt, max_yaw_rate;
  double safety_radius, bound, contact_check, floor_check, success_radius, success_speed;
  /* the ego's collision cylinder (radius, half height, m) and the band of its lowest
   * point's height (m) inside which MuJoCo decides a floor contact (inf: always) */
  double ego_radius, ego_half_height, floor_band;
  double success_bonus, collision_penalty, crash_penalty;
  double cost_scale;  /* -1 / COST_NORMALISER */
  double r_per_krpm2; /* STAGE_R_PER_KRPM2 */
  double action_tolerance;
  double q[13];        /* STAGE_Q */
  float obs_high[OBS_SIZE];
  float obs_low[OBS_SIZE];
  /* per-world arrays, contiguous */
  double* actions;     /* (n, 4) the step's actions; clipped to [-1, 1] in place */
  unsigned char* late; /* (n) 1: the command is late this step; NULL: none is */
  double* ring;        /* (ring_size, n, 4) the last actions sent */
  long long* delay;    /* (n) action delay (control steps) */
  double* applied;     /* (n, 4) the action each world applies */
  double* prev_action; /* (n, 4) the last action sent */
  double* sag_per_s;   /* (n) battery sag (1/s); read when has_sag */
  double* gain0;       /* (n, 4) rotor gains at time 0 (N); read when has_sag */
  double* target;      /* (n, 3) m */
  double* obstacle_start;    /* (n, 3) m */
  double* obstacle_velocity; /* (n, 3) m/s */
  double* obstacle_duration; /* (n) s */
  long long* steps;    /* (n) control steps since the reset */
  long long* hold;     /* (n) the success hold counter */
  float* obs;          /* (n, OBS_SIZE) */
  double* info;        /* (INFO_SIZE, n) */
  unsigned char* flags; /* (FLAG_SIZE, n) 0 or 1 */
  unsigned char* near;  /* (n) NEAR_OBSTACLE | NEAR_FLOOR */
  /* state rows (strided views) */
  cfn_view qpos, qvel, ctrl, userdata, gain, obstacle_mocap;
} cfe_config;

#define INFO(c, k, w) ((c)->info[(long)(k) * (c)->n_worlds + (w)])
#define FLAG_OF(c, k, w) ((c)->flags[(long)(k) * (c)->n_worlds + (w)])

/* ------------------------------------------------------------------ before the physics */
static void before_physics(const cfe_config* c, long w, int head) {
  const long n = c->n_worlds;
  const double* a = c->actions + 4 * w;
  const double* ap = a;
  if (c->ring_size > 1) { /* world w applies the action sent delay[w] steps ago */
    double* slot = c->ring + ((long)head * n + w) * 4;
    for (int k = 0; k < 4; k++) slot[k] = a[k];
    long size = c->ring_size, back = ((head - c->delay[w]) % size + size) % size;
    ap = c->ring + (back * n + w) * 4;
  }
  double* applied = c->applied + 4 * w;
  if (c->late == NULL || !c->late[w]) /* late: the drone keeps the one it has */
    for (int k = 0; k < 4; k++) applied[k] = ap[k];
  for (int k = 0; k < 4; k++) c->prev_action[4 * w + k] = a[k];
  if (c->has_sag) {
    double sag = cfn_max(1.0 - c->sag_per_s[w] * ((double)c->steps[w] * c->control_dt), 0.0);
    for (int k = 0; k < 4; k++) AT(c->gain, w, k) = c->gain0[4 * w + k] * sag;
  }
  if (c->mode == CFN_ROTOR_SPEEDS) { /* the single env's plain-float map */
    for (int k = 0; k < 4; k++) {
      double u = (applied[k] + 1.0) * 0.5;
      AT(c->ctrl, w, k) = u * u;
      INFO(c, INFO_ROTOR_RPM + k, w) = u * c->rpm_max;
    }
  } else { /* action_to_attitude, into the onboard loop's row */
    double* ud = &AT(c->userdata, w, 0);
    ud[COMMAND + 0] = applied[0] * c->max_tilt;
    ud[COMMAND + 1] = applied[1] * c->max_tilt;
    ud[COMMAND + 2] = applied[2] * c->max_yaw_rate;
    ud[COMMAND + 3] = (applied[3] + 1.0) * 0.5 * c->thrust_max_n;
    for (int k = 0; k < 4; k++) ud[RPM_SUM + k] = 0.0;
  }
}

/* ------------------------------------------------------------------ the env core */
/* core.rotate_scalars: S(q) v = v + 2w (u x v) + 2u x (u x v) */
static void rotate_scalars(double w, double x, double y, double z, double a, double b,
                           double cc, double out[3]) {
  double tx = 2.0 * (y * cc - z * b), ty = 2.0 * (z * a - x * cc), tz = 2.0 * (x * b - y * a);
  out[0] = a + w * tx + (y * tz - z * ty);
  out[1] = b + w * ty + (z * tx - x * tz);
  out[2] = cc + w * tz + (x * ty - y * tx);
}

static double norm3(double x, double y, double z) { return sqrt(x * x + y * y + z * z); }

/* core.ego_state: p, q with qw >= 0, body velocity, body rates; 0: not finite */
static int ego_state(const cfe_config* c, long w, double s[13]) {
  double q[4], v[3];
  int finite = 1;
  for (int k = 0; k < 3; k++) s[k] = AT(c->qpos, w, k);
  for (int k = 0; k < 4; k++) q[k] = AT(c->qpos, w, 3 + k);
  for (int k = 0; k < 3; k++) v[k] = AT(c->qvel, w, k);
  for (int k = 0; k < 3; k++) s[10 + k] = AT(c->qvel, w, 3 + k);
  if (q[0] < 0.0) /* core.positive_w */
    for (int k = 0; k < 4; k++) q[k] = -q[k];
  for (int k = 0; k < 4; k++) s[3 + k] = q[k];
  rotate_scalars(q[0], -q[1], -q[2], -q[3], v[0], v[1], v[2], s + 7);
  for (int k = 0; k < 13; k++) finite &= isfinite(s[k]) != 0;
  return finite;
}

/* Scenario.obstacle_state at time t (s) */
static void obstacle_state(const cfe_config* c, long w, double t, double pos[3], double vel[3]) {
  double duration = c->obstacle_duration[w];
  double tau = cfn_min(cfn_max(t, 0.0), duration);
  for (int k = 0; k < 3; k++) {
    pos[k] = c->obstacle_start[3 * w + k] + c->obstacle_velocity[3 * w + k] * tau;
    vel[k] = t < duration ? c->obstacle_velocity[3 * w + k] : 0.0;
    AT(c->obstacle_mocap, w, k) = pos[k];
  }
}

/* observation.build_observation (clipped to the bounds; NaN stays, as np.minimum) */
static void write_obs(const cfe_config* c, long w, const double s[13], const double op[3],
                      const double ov[3], int finite) {
  const double* t = c->target + 3 * w;
  const double* a = c->prev_action + 4 * w;
  double e[3], x[OBS_SIZE];
  rotate_scalars(s[3], s[4], s[5], s[6], s[7], s[8], s[9], e);
  for (int k = 0; k < 3; k++) {
    x[k] = s[k];
    x[3 + k] = t[k] - s[k];
    x[16 + k] = op[k] - s[k];
    x[19 + k] = ov[k] - e[k];
  }
  for (int k = 0; k < 10; k++) x[6 + k] = s[3 + k];
  for (int k = 0; k < 4; k++) x[22 + k] = a[k];
  float* o = c->obs + (long)OBS_SIZE * w;
  for (int k = 0; k < OBS_SIZE; k++) {
    float v = (float)x[k];
    if (v > c->obs_high[k]) v = c->obs_high[k];
    if (v < c->obs_low[k]) v = c->obs_low[k];
    if (!finite && !isfinite(v)) v = 0.0f; /* a diverged world: no NaN to the policy */
    o[k] = v;
  }
}

/* rewards.reward_terms' event terms, the reward (their sum, in REWARD_KEYS' order) and
 * the end of the episode, from the world's flags and stage-cost terms */
static void finish(const cfe_config* c, long w) {
  int collision = FLAG_OF(c, FLAG_COLLISION, w);
  int crash = FLAG_OF(c, FLAG_OUT_OF_BOUNDS, w) | FLAG_OF(c, FLAG_FLOOR_CONTACT, w);
  INFO(c, INFO_REWARD_SUCCESS, w) = c->success_bonus * (double)FLAG_OF(c, FLAG_SUCCESS_COMPLETED, w);
  INFO(c, INFO_REWARD_COLLISION, w) = 0.0 - c->collision_penalty * (double)collision;
  INFO(c, INFO_REWARD_CRASH, w) = 0.0 - c->crash_penalty * (double)crash;
  double r = 0.0;
  for (int k = 0; k < N_REWARD_TERMS; k++) r = r + INFO(c, INFO_REWARD_TERMS + k, w);
  INFO(c, INFO_REWARD, w) = r;
  int terminated = collision | crash | (c->terminate_on_success & FLAG_OF(c, FLAG_IS_SUCCESS, w));
  FLAG_OF(c, FLAG_TERMINATED, w) = (unsigned char)terminated;
  FLAG_OF(c, FLAG_TRUNCATED, w) = (unsigned char)(c->steps[w] >= c->max_episode_steps && !terminated);
}

void cfe_finish(const cfe_config* c, long w) { finish(c, w); }

static void write_state_rows(const cfe_config* c, long w, const double s[13], const double op[3],
                             const double ov[3], double t, double separation, double distance) {
  for (int k = 0; k < 13; k++) INFO(c, INFO_EGO_STATE + k, w) = s[k];
  for (int k = 0; k < 3; k++) {
    INFO(c, INFO_OBSTACLE_POS + k, w) = op[k];
    INFO(c, INFO_OBSTACLE_VEL + k, w) = ov[k];
    INFO(c, INFO_TARGET_POS + k, w) = c->target[3 * w + k];
  }
  INFO(c, INFO_TIME_S, w) = t;
  INFO(c, INFO_SEPARATION_M, w) = separation;
  INFO(c, INFO_DISTANCE_TO_TARGET_M, w) = distance;
}

static void after_physics(const cfe_config* c, long w) {
  const double* tg = c->target + 3 * w;
  double t = (double)(++c->steps[w]) * c->control_dt;
  double op[3], ov[3], s[13], rpm[4];
  obstacle_state(c, w, t, op, ov);
  int finite = ego_state(c, w, s);
  if (c->mode == CFN_ROTOR_SPEEDS) {
    for (int k = 0; k < 4; k++) rpm[k] = INFO(c, INFO_ROTOR_RPM + k, w);
  } else {
    const double* ud = &AT(c->userdata, w, 0);
    for (int k = 0; k < 4; k++) {
      rpm[k] = ud[RPM_SUM + k] / (double)c->n_substeps;
      INFO(c, INFO_ROTOR_RPM + k, w) = rpm[k];
    }
  }
  /* events.EventDetector.detect */
  double x = s[0], y = s[1], z = s[2];
  double separation = norm3(x - op[0], y - op[1], z - op[2]);
  double distance = norm3(x - tg[0], y - tg[1], z - tg[2]);
  write_state_rows(c, w, s, op, ov, t, separation, distance);
  int out_of_bounds = (fabs(x) > c->bound) | (fabs(y) > c->bound) | (fabs(z) > c->bound);
  int collision = separation < c->safety_radius;
  int floor_contact = z <= 0.0;
  int near_target = distance < c->success_radius;
  int holding = near_target & (norm3(s[7], s[8], s[9]) < c->success_speed);
  unsigned char near = 0;
  if (!finite) { /* diverged: out of bounds, no shape checks, no hold */
    out_of_bounds = 1;
    holding = 0;
  } else {
    if (separation < c->contact_check && !collision) near |= NEAR_OBSTACLE;
    if (z < c->floor_check && !floor_contact) { /* the cylinder's lowest point */
      double az = 1.0 - 2.0 * (s[4] * s[4] + s[5] * s[5]); /* world z of body z */
      double lowest = z - c->ego_half_height * fabs(az)
                      - c->ego_radius * sqrt(cfn_max(1.0 - az * az, 0.0));
      if (lowest < -c->floor_band) floor_contact = 1;
      else if (lowest <= c->floor_band) near |= NEAR_FLOOR;
    }
  }
  c->near[w] = near;
  long long hold = (c->hold[w] + 1) * holding;
  c->hold[w] = hold;
  FLAG_OF(c, FLAG_IS_SUCCESS, w) = hold >= c->hold_steps;
  FLAG_OF(c, FLAG_SUCCESS_COMPLETED, w) = hold == c->hold_steps;
  FLAG_OF(c, FLAG_COLLISION, w) = (unsigned char)collision;
  FLAG_OF(c, FLAG_OUT_OF_BOUNDS, w) = (unsigned char)out_of_bounds;
  FLAG_OF(c, FLAG_FLOOR_CONTACT, w) = (unsigned char)floor_contact;
  /* rewards.stage_cost_terms, times -1 / COST_NORMALISER */
  const double* q = c->q;
  double terms[5] = {0.0, 0.0, 0.0, 0.0, 0.0};
  if (finite) {
    double dx = s[0] - tg[0], dy = s[1] - tg[1], dz = s[2] - tg[2], dw = s[3] - 1.0;
    terms[0] = q[0] * (dx * dx) + q[1] * (dy * dy) + q[2] * (dz * dz);
    terms[1] = q[3] * (dw * dw) + q[4] * s[4] * s[4] + q[5] * s[5] * s[5] + q[6] * s[6] * s[6];
    terms[2] = q[7] * s[7] * s[7] + q[8] * s[8] * s[8] + q[9] * s[9] * s[9];
    terms[3] = q[10] * s[10] * s[10] + q[11] * s[11] * s[11] + q[12] * s[12] * s[12];
    double d[4];
    for (int k = 0; k < 4; k++) d[k] = (rpm[k] - c->hover_rpm) * 1e-3;
    terms[4] = c->r_per_krpm2 * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + d[3] * d[3]);
    for (int k = 0; k < 5; k++) terms[k] = terms[k] * c->cost_scale;
  }
  for (int k = 0; k < 5; k++) INFO(c, INFO_REWARD_TERMS + k, w) = terms[k];
  finish(c, w);
  write_obs(c, w, s, op, ov, finite);
}

/* ------------------------------------------------------------------ entry points */
typedef struct {
  const cfe_config* c;
  const cfn_config* physics;
  int head, phase;
} step_job;

static void step_block(void* ctx, long w0, long w1) {
  const step_job* j = (const step_job*)ctx;
  const cfe_config* c = j->c;
  for (long w = w0; w < w1; w++) {
    if (j->phase != CFE_AFTER) before_physics(c, w, j->head);
    if (j->phase == CFE_ALL) cfn_step_world(j->physics, w, c->n_substeps);
    if (j->phase != CFE_BEFORE) after_physics(c, w);
  }
}

/* One control step of every world (phase CFE_ALL: with cf_native.c's physics of sim;
 * CFE_BEFORE / CFE_AFTER: around another engine's), the action ring at slot head.
 * Returns -1 if an action is not finite, -2 if one is outside [-tol, tol] (nothing is
 * changed then); else (worlds ended << 32) | worlds flagged near (0 for CFE_BEFORE). */
long long cfe_step(cfn_sim* sim, const cfe_config* c, int head, int phase) {
  const long n = c->n_worlds;
  if (phase != CFE_AFTER) {
    for (long i = 0; i < 4 * n; i++) {
      double a = c->actions[i];
      if (!isfinite(a)) return -1;
      if (fabs(a) > c->action_tolerance) return -2;
    }
    for (long i = 0; i < 4 * n; i++) c->actions[i] = cfn_min(cfn_max(c->actions[i], -1.0), 1.0);
  }
  if (phase == CFE_ALL && sim == NULL) return -3;
  step_job j = {c, sim == NULL ? NULL : cfn_config_of(sim), head, phase};
  cfn_run(phase == CFE_ALL ? sim : NULL, n, step_block, &j);
  if (phase == CFE_BEFORE) return 0;
  long long n_near = 0, n_done = 0;
  for (long w = 0; w < n; w++) {
    n_near += c->near[w] != 0;
    n_done += FLAG_OF(c, FLAG_TERMINATED, w) | FLAG_OF(c, FLAG_TRUNCATED, w);
  }
  return (n_done << 32) | n_near;
}

/* The rows of the worlds listed as an episode's start reports them: their current
 * state, the obstacle at their time, hover rotor speeds, no events, no reward. */
void cfe_observe(const cfe_config* c, const long long* worlds, long count) {
  for (long i = 0; i < count; i++) {
    long w = (long)worlds[i];
    const double* tg = c->target + 3 * w;
    double t = (double)c->steps[w] * c->control_dt;
    double op[3], ov[3], s[13];
    obstacle_state(c, w, t, op, ov);
    int finite = ego_state(c, w, s);
    double separation = norm3(s[0] - op[0], s[1] - op[1], s[2] - op[2]);
    double distance = norm3(s[0] - tg[0], s[1] - tg[1], s[2] - tg[2]);
    write_state_rows(c, w, s, op, ov, t, separation, distance);
    for (int k = 0; k < 4; k++) INFO(c, INFO_ROTOR_RPM + k, w) = c->hover_rpm;
    for (int k = 0; k <= N_REWARD_TERMS; k++) INFO(c, INFO_REWARD_TERMS + k, w) = 0.0;
    for (int k = 0; k < FLAG_SIZE; k++) FLAG_OF(c, k, w) = 0;
    c->near[w] = 0;
    write_obs(c, w, s, op, ov, finite);
  }
}

int cfe_config_size(void) { return (int)sizeof(cfe_config); }
