/*
 * cfo_policy.h - the cf-overtake student on board: observation, canonical-frame
 * features, normalisation, MLP and the map to send_setpoint's arguments.
 *
 * C99, no dynamic memory, no libm (sqrtf is the FPU's square root, built in with
 * -fno-math-errno; tanh and exp are in cfo_policy.c). The network and every constant
 * come from cfo_model.h / cfo_model.c, written by cf_overtake.onboard from a student
 * file and the package's constants.
 *
 * Frames and units follow CfOvertake-v0 (cf_overtake/envs/observation.py): world
 * x, y, z (m) with z up, quaternion (w, x, y, z) body -> world, body rates (rad/s).
 */
#ifndef CFO_POLICY_H
#define CFO_POLICY_H

#include <stdint.h>

#include "cfo_model.h"

/* The arguments of cflib's Commander.send_setpoint / the firmware's RPYT setpoint. */
typedef struct {
    float roll_deg;     /* roll (deg), right-handed about body x */
    float pitch_deg;    /* pitch (deg), right-handed about body y (nose down > 0);
                           cflib negates it on the wire, the firmware undoes that */
    float yaw_rate_dps; /* yaw rate (deg/s) in the firmware's legacy (negated) sense */
    uint16_t thrust;    /* thrust command, 0..CFO_THRUST_CMD_CLIP (of 65535) */
} cfo_setpoint_t;

/* Return codes of cfo_policy_act. */
#define CFO_OK 0
#define CFO_NOT_FINITE (-1) /* an observation or action entry is NaN or infinite */

/* A new episode: the next observation's remembered past is its own (history students). */
void cfo_policy_reset(void);

/*
 * The observation (CFO_OBS_SIZE floats, CfOvertake-v0's layout) of the onboard
 * estimate and the host's target and obstacle; clipped to the env's bounds.
 * pos_m: world position (m); quat_wxyz: unit quaternion body -> world;
 * vel_world_mps: world velocity (m/s); rates_radps: body rates (rad/s);
 * target_m, obstacle_pos_m: world (m); obstacle_vel_mps: world (m/s);
 * prev_action: the last action sent (normalised, [-1, 1]).
 */
void cfo_build_observation(const float pos_m[3], const float quat_wxyz[4],
                           const float vel_world_mps[3], const float rates_radps[3],
                           const float target_m[3], const float obstacle_pos_m[3],
                           const float obstacle_vel_mps[3], const float prev_action[4],
                           float obs[CFO_OBS_SIZE]);

/* The canonical-frame features (CFO_CANONICAL_SIZE) of one observation. */
void cfo_canonical_features(const float obs[CFO_OBS_SIZE], float features[CFO_CANONICAL_SIZE]);

/*
 * The network's input (CFO_INPUT_SIZE, before normalisation) of one observation: its
 * features, then CFO_HISTORY_STEPS remembered blocks, most recent first. Advances the
 * history (call once per control step, in order).
 */
void cfo_policy_input(const float obs[CFO_OBS_SIZE], float input[CFO_INPUT_SIZE]);

/* The action (4, in [-1, 1]) of one input: normalisation, tanh MLP, clip. Pure. */
void cfo_policy_forward(const float input[CFO_INPUT_SIZE], float action[CFO_ACTION_SIZE]);

/*
 * cfo_policy_input then cfo_policy_forward. Returns CFO_OK, or CFO_NOT_FINITE (action
 * left untouched, history not advanced) for an observation with NaN or inf.
 */
int cfo_policy_act(const float obs[CFO_OBS_SIZE], float action[CFO_ACTION_SIZE]);

/* send_setpoint's roll, pitch, yaw rate and thrust of an attitude action. */
void cfo_action_to_setpoint(const float action[CFO_ACTION_SIZE], cfo_setpoint_t *setpoint);

/* tanh (absolute error < 2e-7 on the reals), without libm. */
float cfo_tanhf(float x);

#endif /* CFO_POLICY_H */
