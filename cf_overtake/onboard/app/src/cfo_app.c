/*
 * cfo_app.c - the cf-overtake student flying on board the Crazyflie (firmware app layer).
 *
 * The host only says where to go and where the other drone is:
 *   params  cfo.tgtX/Y/Z   target (world, m);  cfo.startZ  take-off height (m);
 *           cfo.start      1: take off, hand over to the policy, fly to the target;
 *   app channel            obstacle packets (cfo_obstacle_packet_t): position (m) and
 *                          velocity (m/s), world; a packet with CFO_CMD_LAND lands.
 * Every CFO_PERIOD_MS the app reads the onboard estimate (log variables stateEstimate.*,
 * gyro.*), builds the student's observation, runs the policy (cfo_policy.c) and sends
 * its attitude setpoint through the commander, as a send_setpoint from the host would
 * arrive (crtp_commander_rpyt's decoding, cflib's pitch negation).
 *
 * On its own, with no host in the loop: no obstacle update for CFO_STALE_MS -> hold the
 * position where it is; none for CFO_LAND_AFTER_MS -> land at CFO_LANDING_MPS and stop
 * the motors CFO_MOTORS_OFF_M above the take-off height. The setpoints keep coming from
 * the app, so the firmware's commander watchdog never cuts the motors mid-air.
 */
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "FreeRTOS.h"
#include "task.h"

#include "app.h"
#include "app_channel.h"
#include "commander.h"
#include "debug.h"
#include "log.h"
#include "param.h"
#include "usec_time.h"

#include "cfo_app_config.h"
#include "cfo_policy.h"

#define DEBUG_MODULE "CFO"

#define CFO_CMD_OBSTACLE 0
#define CFO_CMD_LAND 1

/* One app-channel packet from the host, 26 bytes (<= APPCHANNEL_MTU), little endian:
 *   0      uint8   command: CFO_CMD_OBSTACLE or CFO_CMD_LAND
 *   1      uint8   sequence: increments per packet (a repeated one is not fresh)
 *   2-13   float3  obstacle position, world (m)
 *   14-25  float3  obstacle velocity, world (m/s)
 * Decoded with memcpy: the floats are not word-aligned, and the FPU's loads fault on
 * unaligned addresses. */
#define CFO_PACKET_SIZE 26

typedef struct {
    uint8_t command;
    uint8_t sequence;
    float pos_m[3];
    float vel_mps[3];
} cfo_obstacle_packet_t;

static void cfo_decode(const uint8_t raw[CFO_PACKET_SIZE], cfo_obstacle_packet_t *p)
{
    p->command = raw[0];
    p->sequence = raw[1];
    memcpy(p->pos_m, raw + 2, sizeof(p->pos_m));
    memcpy(p->vel_mps, raw + 14, sizeof(p->vel_mps));
}

typedef enum {
    CFO_IDLE = 0,
    CFO_TAKEOFF,
    CFO_POLICY,
    CFO_HOLD,
    CFO_LAND,
    CFO_DONE,
} cfo_phase_t;

/* params */
static float target_m[3];
static float start_z_m;
static uint8_t start_request;

/* logs */
static uint8_t phase = CFO_IDLE;
static uint32_t obstacle_age_ms;
static uint32_t inference_us;
static uint16_t thrust_command;

/* the estimate, read through the log API */
typedef struct {
    logVarId_t pos[3], vel[3], quat[4], gyro[3];
} cfo_estimate_ids_t;

typedef struct {
    float pos_m[3], vel_mps[3], quat_wxyz[4], rates_radps[3];
} cfo_estimate_t;

static void cfo_estimate_ids(cfo_estimate_ids_t *ids)
{
    static const char *const pos[3] = {"x", "y", "z"};
    static const char *const vel[3] = {"vx", "vy", "vz"};
    static const char *const quat[4] = {"qw", "qx", "qy", "qz"};
    int i;
    for (i = 0; i < 3; i++) {
        ids->pos[i] = logGetVarId("stateEstimate", pos[i]);
        ids->vel[i] = logGetVarId("stateEstimate", vel[i]);
        ids->gyro[i] = logGetVarId("gyro", pos[i]);
    }
    for (i = 0; i < 4; i++) {
        ids->quat[i] = logGetVarId("stateEstimate", quat[i]);
    }
}

static void cfo_read_estimate(const cfo_estimate_ids_t *ids, cfo_estimate_t *e)
{
    int i;
    for (i = 0; i < 3; i++) {
        e->pos_m[i] = logGetFloat(ids->pos[i]);
        e->vel_mps[i] = logGetFloat(ids->vel[i]);
        /* gyro.* is deg/s about the body axes (x forward, y left, z up) */
        e->rates_radps[i] = logGetFloat(ids->gyro[i]) * CFO_RAD_PER_DEG;
    }
    for (i = 0; i < 4; i++) {
        e->quat_wxyz[i] = logGetFloat(ids->quat[i]); /* body -> world */
    }
}

/* The policy's setpoint as the firmware decodes a host's send_setpoint (angle mode for
 * roll and pitch, rate mode for yaw): cflib sends -pitch, crtp_commander_rpyt negates
 * the legacy yaw rate; thrust commands below the firmware's minimum are 0. */
static void cfo_send_attitude(const cfo_setpoint_t *sp)
{
    setpoint_t s;
    memset(&s, 0, sizeof(s));
    s.mode.x = modeDisable;
    s.mode.y = modeDisable;
    s.mode.z = modeDisable;
    s.mode.roll = modeAbs;
    s.mode.pitch = modeAbs;
    s.mode.yaw = modeVelocity;
    s.attitude.roll = sp->roll_deg;
    s.attitude.pitch = -sp->pitch_deg;
    s.attitudeRate.yaw = -sp->yaw_rate_dps;
    s.thrust = sp->thrust < CFO_THRUST_CMD_MIN_ACTIVE ? 0.0f : (float)sp->thrust;
    commanderSetSetpoint(&s, COMMANDER_PRIORITY_CRTP);
}

/* Hold a position with the firmware's own position controller (yaw rate 0). */
static void cfo_send_position(const float p[3])
{
    setpoint_t s;
    memset(&s, 0, sizeof(s));
    s.mode.x = modeAbs;
    s.mode.y = modeAbs;
    s.mode.z = modeAbs;
    s.mode.yaw = modeVelocity;
    s.position.x = p[0];
    s.position.y = p[1];
    s.position.z = p[2];
    commanderSetSetpoint(&s, COMMANDER_PRIORITY_CRTP);
}

/* Motors off: a zero-thrust setpoint, then the priority handed back to other sources. */
static void cfo_send_stop(void)
{
    setpoint_t s;
    memset(&s, 0, sizeof(s));
    commanderSetSetpoint(&s, COMMANDER_PRIORITY_CRTP);
    commanderRelaxPriority();
}

static void cfo_copy3(float dst[3], const float src[3])
{
    dst[0] = src[0];
    dst[1] = src[1];
    dst[2] = src[2];
}

/* The hold / landing reference starts where the drone is. */
static void cfo_reference_here(const cfo_estimate_t *e, float hold_m[3], float *reference_z_m)
{
    cfo_copy3(hold_m, e->pos_m);
    *reference_z_m = e->pos_m[2];
}

void appMain(void)
{
    cfo_estimate_ids_t ids;
    cfo_estimate_t est;
    cfo_obstacle_packet_t packet;
    uint8_t raw[CFO_PACKET_SIZE];
    float obstacle_pos[3] = {0.0f, 0.0f, 0.0f}, obstacle_vel[3] = {0.0f, 0.0f, 0.0f};
    float hold_m[3] = {0.0f, 0.0f, 0.0f}, ground_z_m = 0.0f, reference_z_m = 0.0f;
    float prev_action[CFO_ACTION_SIZE] = CFO_HOVER_ACTION;
    bool have_obstacle = false;
    uint8_t last_sequence = 0;
    TickType_t last_update = 0, settled_since = 0, landing_since = 0;
    TickType_t wake = xTaskGetTickCount();

    cfo_estimate_ids(&ids);
    DEBUG_PRINT("cf-overtake policy ready (%d inputs, %d layers)\n", CFO_INPUT_SIZE,
                CFO_N_LAYERS);

    while (1) {
        TickType_t now;
        vTaskDelayUntil(&wake, M2T(CFO_PERIOD_MS));
        now = xTaskGetTickCount();

        cfo_read_estimate(&ids, &est);
        /* every obstacle packet that arrived since the last tick (non-blocking) */
        while (appchannelReceiveDataPacket(raw, sizeof(raw), 0) == sizeof(raw)) {
            cfo_decode(raw, &packet);
            if (packet.command == CFO_CMD_LAND && phase != CFO_IDLE && phase != CFO_DONE &&
                phase != CFO_LAND) {
                cfo_reference_here(&est, hold_m, &reference_z_m);
                landing_since = now;
                phase = CFO_LAND;
            } else if (packet.command == CFO_CMD_OBSTACLE &&
                       (!have_obstacle || packet.sequence != last_sequence)) {
                cfo_copy3(obstacle_pos, packet.pos_m);
                cfo_copy3(obstacle_vel, packet.vel_mps);
                last_sequence = packet.sequence;
                last_update = now;
                have_obstacle = true;
            }
        }
        obstacle_age_ms = have_obstacle ? T2M(now - last_update) : UINT32_MAX;

        switch ((cfo_phase_t)phase) {
        case CFO_IDLE:
            if (start_request && start_z_m > CFO_MOTORS_OFF_M) {
                start_request = 0;
                cfo_reference_here(&est, hold_m, &reference_z_m);
                ground_z_m = est.pos_m[2];
                settled_since = now;
                phase = CFO_TAKEOFF;
            }
            break;
        case CFO_TAKEOFF:
            /* climb at CFO_TAKEOFF_MPS to the start height, settle, then hand over */
            reference_z_m += CFO_TAKEOFF_MPS * (CFO_PERIOD_MS * 1e-3f);
            if (reference_z_m > start_z_m) {
                reference_z_m = start_z_m;
            }
            hold_m[2] = reference_z_m;
            cfo_send_position(hold_m);
            if (reference_z_m < start_z_m ||
                __builtin_fabsf(est.pos_m[2] - start_z_m) > CFO_SETTLE_TOLERANCE_M) {
                settled_since = now;
            } else if (T2M(now - settled_since) >= CFO_SETTLE_MS &&
                       obstacle_age_ms <= CFO_STALE_MS) {
                cfo_policy_reset();
                phase = CFO_POLICY;
            }
            break;
        case CFO_POLICY: {
            float obs[CFO_OBS_SIZE], action[CFO_ACTION_SIZE], predicted[3];
            cfo_setpoint_t sp;
            uint64_t t0;
            int i;
            if (obstacle_age_ms > CFO_STALE_MS) {
                cfo_copy3(hold_m, est.pos_m); /* no news of the other drone: stop here */
                phase = CFO_HOLD;
                cfo_send_position(hold_m);
                break;
            }
            for (i = 0; i < 3; i++) { /* where the obstacle is now, from its last update */
                predicted[i] = obstacle_pos[i] + obstacle_vel[i] * (obstacle_age_ms * 1e-3f);
            }
            t0 = usecTimestamp();
            cfo_build_observation(est.pos_m, est.quat_wxyz, est.vel_mps, est.rates_radps,
                                  target_m, predicted, obstacle_vel, prev_action, obs);
            if (cfo_policy_act(obs, action) != CFO_OK) {
                cfo_copy3(hold_m, est.pos_m);
                phase = CFO_HOLD;
                cfo_send_position(hold_m);
                break;
            }
            cfo_action_to_setpoint(action, &sp);
            inference_us = (uint32_t)(usecTimestamp() - t0);
            thrust_command = sp.thrust;
            cfo_send_attitude(&sp);
            for (i = 0; i < CFO_ACTION_SIZE; i++) {
                prev_action[i] = action[i];
            }
            break;
        }
        case CFO_HOLD:
            cfo_send_position(hold_m);
            if (obstacle_age_ms <= CFO_STALE_MS) { /* updates are back: fly on */
                const float hover[CFO_ACTION_SIZE] = CFO_HOVER_ACTION;
                memcpy(prev_action, hover, sizeof(prev_action));
                cfo_policy_reset();
                phase = CFO_POLICY;
            } else if (obstacle_age_ms > CFO_LAND_AFTER_MS) {
                cfo_reference_here(&est, hold_m, &reference_z_m);
                landing_since = now;
                phase = CFO_LAND;
            }
            break;
        case CFO_LAND:
            /* descend at CFO_LANDING_MPS above where it is; motors off near the floor */
            reference_z_m -= CFO_LANDING_MPS * (CFO_PERIOD_MS * 1e-3f);
            hold_m[2] = reference_z_m;
            if (est.pos_m[2] < ground_z_m + CFO_MOTORS_OFF_M ||
                T2M(now - landing_since) > CFO_LANDING_TIMEOUT_MS) {
                cfo_send_stop();
                phase = CFO_DONE;
            } else {
                cfo_send_position(hold_m);
            }
            break;
        case CFO_DONE:
        default:
            break;
        }
    }
}

PARAM_GROUP_START(cfo)
PARAM_ADD(PARAM_FLOAT, tgtX, &target_m[0])
PARAM_ADD(PARAM_FLOAT, tgtY, &target_m[1])
PARAM_ADD(PARAM_FLOAT, tgtZ, &target_m[2])
PARAM_ADD(PARAM_FLOAT, startZ, &start_z_m)
PARAM_ADD(PARAM_UINT8, start, &start_request)
PARAM_GROUP_STOP(cfo)

LOG_GROUP_START(cfo)
LOG_ADD(LOG_UINT8, phase, &phase)
LOG_ADD(LOG_UINT32, obsAgeMs, &obstacle_age_ms)
LOG_ADD(LOG_UINT32, inferUs, &inference_us)
LOG_ADD(LOG_UINT16, thrust, &thrust_command)
LOG_GROUP_STOP(cfo)
