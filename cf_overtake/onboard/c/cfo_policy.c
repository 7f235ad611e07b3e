/*
 * cfo_policy.c - the student's forward pass on board (see cfo_policy.h).
 *
 * The arithmetic is float32, in the order of the torch student
 * (cf_overtake/policies/student_network.py): features, (x - mean) * inv_std, tanh
 * layers, a linear head, a clip to [-1, 1]. The map to send_setpoint is double, in the
 * order of cf_overtake/envs/actions.py and cf_overtake/hardware/conversions.py, so the
 * thrust command's rounding is theirs (on a Cortex-M4F the few double operations are
 * libgcc's soft-float, not libm).
 */
#include "cfo_policy.h"

#if CFO_HISTORY_STEPS > 0
/* The remembered blocks, a ring: cfo_ring[cfo_ring_head] is the most recent. */
static float cfo_ring[CFO_HISTORY_STEPS][CFO_HISTORY_BLOCK];
static uint8_t cfo_ring_head;
static uint8_t cfo_ring_started;
#endif

/* Layer outputs, ping-pong. */
static float cfo_hidden_a[CFO_MAX_WIDTH];
static float cfo_hidden_b[CFO_MAX_WIDTH];
static float cfo_input[CFO_INPUT_SIZE];

void cfo_policy_reset(void)
{
#if CFO_HISTORY_STEPS > 0
    cfo_ring_started = 0;
    cfo_ring_head = 0;
#endif
}

/* ------------------------------------------------------------------ maths */

/* e^y for 0 <= y <= 2 * CFO_TANH_SATURATE: y = k ln2 + r (Cody-Waite), e^r to r^7. */
static float cfo_expf(float y)
{
    union {
        float f;
        uint32_t u;
    } scale;
    const int k = (int)(y * 1.44269504f + 0.5f);
    const float r = (y - (float)k * 0.693359375f) - (float)k * -2.12194440e-4f;
    const float p =
        1.0f + r * (1.0f + r * (0.5f + r * (1.66666667e-1f + r * (4.16666667e-2f +
        r * (8.33333333e-3f + r * (1.38888889e-3f + r * 1.98412698e-4f))))));
    scale.u = (uint32_t)(k + 127) << 23;
    return p * scale.f;
}

float cfo_tanhf(float x)
{
    const float a = x < 0.0f ? -x : x;
    float t;
    if (a < 0.25f) {
        /* Taylor to x^9: the next term is < 2.2e-9 here */
        const float s = a * a;
        t = a + a * s * (-3.33333333e-1f + s * (1.33333333e-1f + s * (-5.39682540e-2f +
            s * 2.18694885e-2f)));
    } else {
        /* tanh(9) rounds to 1 in float32: saturate there (and keep e^2a finite) */
        const float e = cfo_expf(2.0f * (a < CFO_TANH_SATURATE ? a : CFO_TANH_SATURATE));
        t = 1.0f - 2.0f / (e + 1.0f);
    }
    return x < 0.0f ? -t : t;
}

static float cfo_clip(float v, float lo, float hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* v is neither NaN nor infinite (v - v is 0 exactly then, NaN otherwise). */
static int cfo_finite(float v)
{
    return (v - v) == 0.0f;
}

/* ------------------------------------------------------------------ observation */

void cfo_build_observation(const float pos_m[3], const float quat_wxyz[4],
                           const float vel_world_mps[3], const float rates_radps[3],
                           const float target_m[3], const float obstacle_pos_m[3],
                           const float obstacle_vel_mps[3], const float prev_action[4],
                           float obs[CFO_OBS_SIZE])
{
    float w = quat_wxyz[0], x = quat_wxyz[1], y = quat_wxyz[2], z = quat_wxyz[3];
    float a, b, c, tx, ty, tz;
    int i;
    if (w < 0.0f) { /* the env's observation keeps qw >= 0 */
        w = -w;
        x = -x;
        y = -y;
        z = -z;
    }
    for (i = 0; i < 3; i++) {
        obs[CFO_OBS_POS + i] = pos_m[i];
        obs[CFO_OBS_TARGET_REL + i] = target_m[i] - pos_m[i];
        obs[CFO_OBS_RATE + i] = rates_radps[i];
        obs[CFO_OBS_OBST_REL_POS + i] = obstacle_pos_m[i] - pos_m[i];
        obs[CFO_OBS_OBST_REL_VEL + i] = obstacle_vel_mps[i] - vel_world_mps[i];
    }
    obs[CFO_OBS_QUAT + 0] = w;
    obs[CFO_OBS_QUAT + 1] = x;
    obs[CFO_OBS_QUAT + 2] = y;
    obs[CFO_OBS_QUAT + 3] = z;
    /* body velocity S(q)^T v = v + 2w (v x u) + 2u x (u x v), u = (x, y, z) */
    a = vel_world_mps[0];
    b = vel_world_mps[1];
    c = vel_world_mps[2];
    tx = 2.0f * (y * c - z * b);
    ty = 2.0f * (z * a - x * c);
    tz = 2.0f * (x * b - y * a);
    obs[CFO_OBS_VEL + 0] = a - w * tx + (y * tz - z * ty);
    obs[CFO_OBS_VEL + 1] = b - w * ty + (z * tx - x * tz);
    obs[CFO_OBS_VEL + 2] = c - w * tz + (x * ty - y * tx);
    for (i = 0; i < 4; i++) {
        obs[CFO_OBS_PREV_ACTION + i] = prev_action[i];
    }
    for (i = 0; i < CFO_OBS_SIZE; i++) {
        obs[i] = cfo_clip(obs[i], -cfo_obs_high[i], cfo_obs_high[i]);
    }
}

/* ------------------------------------------------------------------ features */

static float cfo_clip_wall(float d)
{
    return cfo_clip(d, 0.0f, CFO_WALL_RANGE_M);
}

void cfo_canonical_features(const float obs[CFO_OBS_SIZE], float f[CFO_CANONICAL_SIZE])
{
    const float *p = obs + CFO_OBS_POS, *t = obs + CFO_OBS_TARGET_REL;
    const float *o = obs + CFO_OBS_OBST_REL_POS, *u = obs + CFO_OBS_OBST_REL_VEL;
    const float w = obs[CFO_OBS_QUAT], x = obs[CFO_OBS_QUAT + 1];
    const float y = obs[CFO_OBS_QUAT + 2], z = obs[CFO_OBS_QUAT + 3];
    /* body x and z axes in the world frame (columns 1 and 3 of S(q)) */
    const float bxx = 1.0f - 2.0f * (y * y + z * z), bxy = 2.0f * (x * y + w * z);
    const float bxz = 2.0f * (x * z - w * y);
    const float bzx = 2.0f * (x * z + w * y), bzy = 2.0f * (y * z - w * x);
    const float bzz = 1.0f - 2.0f * (x * x + y * y);
    const float h = __builtin_sqrtf(bxx * bxx + bxy * bxy);
    const float c = h > CFO_HEADING_EPS ? bxx / h : 1.0f;
    const float s = h > CFO_HEADING_EPS ? bxy / h : 0.0f;
    const float bound = CFO_BOUND_M;
    int i;
    f[0] = c * t[0] + s * t[1];
    f[1] = c * t[1] - s * t[0];
    f[2] = t[2];
    f[3] = c * bzx + s * bzy;
    f[4] = c * bzy - s * bzx;
    f[5] = bzz;
    f[6] = h;
    f[7] = bxz;
    for (i = 0; i < 3; i++) {
        f[8 + i] = obs[CFO_OBS_VEL + i];
        f[11 + i] = obs[CFO_OBS_RATE + i];
    }
    f[14] = c * o[0] + s * o[1];
    f[15] = c * o[1] - s * o[0];
    f[16] = o[2];
    f[17] = c * u[0] + s * u[1];
    f[18] = c * u[1] - s * u[0];
    f[19] = u[2];
    for (i = 0; i < 4; i++) {
        f[20 + i] = obs[CFO_OBS_PREV_ACTION + i];
    }
    f[24] = cfo_clip_wall(p[2]);
    f[25] = cfo_clip_wall(bound - p[2]);
    f[26] = cfo_clip_wall(bound - p[0]);
    f[27] = cfo_clip_wall(bound + p[0]);
    f[28] = cfo_clip_wall(bound - p[1]);
    f[29] = cfo_clip_wall(bound + p[1]);
}

void cfo_policy_input(const float obs[CFO_OBS_SIZE], float input[CFO_INPUT_SIZE])
{
#if CFO_HISTORY_STEPS > 0
    int k, j;
#endif
#if CFO_FEATURES_CANONICAL
    cfo_canonical_features(obs, input);
#else
    int i;
    for (i = 0; i < CFO_OBS_SIZE; i++) {
        input[i] = obs[i];
    }
#endif
#if CFO_HISTORY_STEPS > 0
    if (!cfo_ring_started) { /* the past of an episode's first step is itself */
        for (k = 0; k < CFO_HISTORY_STEPS; k++) {
            for (j = 0; j < CFO_HISTORY_BLOCK; j++) {
                cfo_ring[k][j] = obs[cfo_history_source[j]];
            }
        }
        cfo_ring_started = 1;
    }
    for (k = 0; k < CFO_HISTORY_STEPS; k++) {
        const float *block = cfo_ring[(cfo_ring_head + k) % CFO_HISTORY_STEPS];
        for (j = 0; j < CFO_HISTORY_BLOCK; j++) {
            input[CFO_FEATURE_SIZE + CFO_HISTORY_BLOCK * k + j] = block[j];
        }
    }
    /* this step becomes the most recent block: overwrite the oldest */
    cfo_ring_head = (uint8_t)((cfo_ring_head + CFO_HISTORY_STEPS - 1) % CFO_HISTORY_STEPS);
    for (j = 0; j < CFO_HISTORY_BLOCK; j++) {
        cfo_ring[cfo_ring_head][j] = obs[cfo_history_source[j]];
    }
#endif
}

/* ------------------------------------------------------------------ network */

/* y = W x + b, W (n_out, n_in) row-major; four partial sums per row. */
static void cfo_dense(const float *weight, const float *bias, const float *x, float *y,
                      int n_in, int n_out)
{
    int o, i;
    for (o = 0; o < n_out; o++) {
        const float *row = weight + (long)o * n_in;
        float s0 = 0.0f, s1 = 0.0f, s2 = 0.0f, s3 = 0.0f;
        for (i = 0; i + 4 <= n_in; i += 4) {
            s0 += row[i] * x[i];
            s1 += row[i + 1] * x[i + 1];
            s2 += row[i + 2] * x[i + 2];
            s3 += row[i + 3] * x[i + 3];
        }
        for (; i < n_in; i++) {
            s0 += row[i] * x[i];
        }
        y[o] = bias[o] + ((s0 + s1) + (s2 + s3));
    }
}

void cfo_policy_forward(const float input[CFO_INPUT_SIZE], float action[CFO_ACTION_SIZE])
{
    float *x = cfo_input, *y = cfo_hidden_a;
    int layer, i;
    for (i = 0; i < CFO_INPUT_SIZE; i++) {
        cfo_input[i] = (input[i] - cfo_input_mean[i]) * cfo_input_inv_std[i];
    }
    for (layer = 0; layer < CFO_N_LAYERS; layer++) {
        const cfo_layer_t *l = &cfo_layers[layer];
        cfo_dense(l->weight, l->bias, x, y, l->n_in, l->n_out);
        if (layer + 1 < CFO_N_LAYERS) {
            for (i = 0; i < l->n_out; i++) {
                y[i] = cfo_tanhf(y[i]);
            }
        }
        x = y;
        y = (y == cfo_hidden_a) ? cfo_hidden_b : cfo_hidden_a;
    }
    for (i = 0; i < CFO_ACTION_SIZE; i++) {
        action[i] = cfo_clip(x[i], -1.0f, 1.0f);
    }
}

int cfo_policy_act(const float obs[CFO_OBS_SIZE], float action[CFO_ACTION_SIZE])
{
    static float input[CFO_INPUT_SIZE];
    float out[CFO_ACTION_SIZE];
    int i;
    for (i = 0; i < CFO_OBS_SIZE; i++) {
        if (!cfo_finite(obs[i])) {
            return CFO_NOT_FINITE;
        }
    }
    cfo_policy_input(obs, input);
    cfo_policy_forward(input, out);
    for (i = 0; i < CFO_ACTION_SIZE; i++) {
        if (!cfo_finite(out[i])) {
            return CFO_NOT_FINITE;
        }
        action[i] = out[i];
    }
    return CFO_OK;
}

/* ------------------------------------------------------------------ setpoint */

/* Collective thrust (N) -> the firmware's thrust command: cmd = T / (4 Tmax_motor) *
 * cmd_max, rounded half to even (Python's round), clipped to [0, CFO_THRUST_CMD_CLIP]. */
static uint16_t cfo_thrust_to_command(double thrust_n)
{
    const double cmd = thrust_n * CFO_THRUST_CMD_MAX / (4.0 * CFO_MOTOR_THRUST_MAX_N);
    long n;
    double frac;
    if (!(cmd > 0.0)) { /* also NaN */
        return 0;
    }
    if (cmd >= (double)CFO_THRUST_CMD_CLIP) {
        return (uint16_t)CFO_THRUST_CMD_CLIP;
    }
    n = (long)cmd; /* truncation = floor for cmd > 0 */
    frac = cmd - (double)n;
    if (frac > 0.5 || (frac == 0.5 && (n & 1L))) {
        n++;
    }
    return (uint16_t)n;
}

void cfo_action_to_setpoint(const float action[CFO_ACTION_SIZE], cfo_setpoint_t *setpoint)
{
    /* the attitude command (rad, rad/s, N), as cf_overtake.envs.actions.action_to_attitude */
    const double roll_rad = (double)action[0] * CFO_MAX_TILT_RAD;
    const double pitch_rad = (double)action[1] * CFO_MAX_TILT_RAD;
    const double yaw_rate_radps = (double)action[2] * CFO_MAX_YAW_RATE_RADPS;
    const double thrust_n = ((double)action[3] + 1.0) * 0.5 * CFO_THRUST_MAX_N;
    /* send_setpoint's arguments, as cf_overtake.hardware.conversions.attitude_to_setpoint */
    setpoint->roll_deg = (float)(roll_rad * CFO_RAD_TO_DEG);
    setpoint->pitch_deg = (float)(pitch_rad * CFO_RAD_TO_DEG);
    setpoint->yaw_rate_dps = (float)(-(yaw_rate_radps * CFO_RAD_TO_DEG)); /* firmware negates */
    setpoint->thrust = cfo_thrust_to_command(thrust_n);
}
