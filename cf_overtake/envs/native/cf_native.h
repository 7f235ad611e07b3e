/* What cf_native.c (the physics) shares with cf_env.c (the env step around it). */
#ifndef CF_NATIVE_H
#define CF_NATIVE_H

enum { CFN_ROTOR_SPEEDS = 0, CFN_ATTITUDE = 1 };
enum { CFN_EULER = 0, CFN_RK4 = 1 };

typedef struct {
  double* p; /* NULL: absent */
  long ws;   /* world stride (doubles) */
  long es;   /* element stride (doubles) */
} cfn_view;

typedef struct {
  int n_worlds;
  int mode;
  int integrator;
  double dt; /* physics substep (s) */
  /* state */
  cfn_view time;     /* (1) s, may be absent */
  cfn_view qpos;     /* (7) p (m), q (w first) */
  cfn_view qvel;     /* (6) world velocity (m/s), body rates (rad/s) */
  cfn_view ctrl;     /* (4) (Omega / U_max)^2 */
  cfn_view act;      /* (4) lagged ctrl; absent: no lag */
  cfn_view xfrc;     /* (6) world force (N) and torque (N m) at the centre of mass; may be absent */
  cfn_view userdata; /* (USERDATA_SIZE) attitude loop rows (attitude mode) */
  /* parameters */
  cfn_view mass;    /* (1) kg */
  cfn_view inertia; /* (3) principal moments (kg m^2) */
  cfn_view gravity; /* (3) world gravity (m/s^2), e.g. (0, 0, -9.81) */
  cfn_view rotor_x; /* (4) body x of each rotor (m) */
  cfn_view rotor_y; /* (4) body y of each rotor (m) */
  cfn_view gain;    /* (4) rotor force at ctrl 1 (N) */
  cfn_view yaw;     /* (4) reaction torque about body z per unit force, signed (m) */
  cfn_view tau;     /* (4) motor time constant (s); read only when act is present */
} cfn_config;

/* fmax(x, lo) and fmin(x, hi) for bounds that are not NaN, written as comparisons
 * (at -std=c99 fmin / fmax are library calls): the same results, a NaN x included */
static inline double cfn_max(double x, double lo) { return x >= lo ? x : lo; }
static inline double cfn_min(double x, double hi) { return x <= hi ? x : hi; }

#define AT(v, w, k) ((v).p[(long)(w) * (v).ws + (long)(k) * (v).es])

typedef struct cfn_sim cfn_sim;

/* world w of c advanced by nstep substeps, in place */
void cfn_step_world(const cfn_config* c, long w, int nstep);

/* job(ctx, w0, w1) over the blocks of worlds [0, n_worlds) of s's configuration, on
 * its pool (the caller's thread runs the first block); s may be NULL: one block */
typedef void (*cfn_job)(void* ctx, long w0, long w1);
void cfn_run(cfn_sim* s, long n_worlds, cfn_job job, void* ctx);

/* the configuration s steps (its state rows and parameters) */
const cfn_config* cfn_config_of(const cfn_sim* s);

#endif
