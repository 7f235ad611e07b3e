/*
 * cfo_host_firmware.h - the few firmware interfaces cfo_app.c uses, for a host build
 * that tests the app's logic (tests/test_onboard_app.py): FreeRTOS ticks, the app
 * channel, the commander, log / param lookups, the microsecond clock. Names and types
 * follow the firmware's headers; the implementation (cfo_host_firmware.c) is a test
 * double driven from Python, one tick at a time.
 */
#ifndef CFO_HOST_FIRMWARE_H
#define CFO_HOST_FIRMWARE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* FreeRTOS: 1 tick = 1 ms (the Crazyflie's configTICK_RATE_HZ) */
typedef uint32_t TickType_t;
#define M2T(X) ((TickType_t)(X))
#define T2M(X) ((uint32_t)(X))
TickType_t xTaskGetTickCount(void);
void vTaskDelayUntil(TickType_t *previous_wake, TickType_t increment);

/* app channel */
size_t appchannelReceiveDataPacket(void *buffer, size_t max_length, int timeout_ms);

/* commander (stabilizer_types.h) */
typedef enum { modeDisable = 0, modeAbs, modeVelocity } stab_mode_t;
typedef struct {
    stab_mode_t x, y, z, roll, pitch, yaw, quat;
} setpoint_mode_t;
typedef struct {
    uint32_t timestamp;
    float roll, pitch, yaw;
} attitude_t;
typedef struct {
    uint32_t timestamp;
    float x, y, z;
} point_t;
typedef struct setpoint_s {
    uint32_t timestamp;
    attitude_t attitude;     /* deg */
    attitude_t attitudeRate; /* deg/s */
    float thrust;
    point_t position; /* m */
    point_t velocity; /* m/s */
    setpoint_mode_t mode;
} setpoint_t;
#define COMMANDER_PRIORITY_CRTP 2
void commanderSetSetpoint(setpoint_t *setpoint, int priority);
void commanderRelaxPriority(void);

/* log / param */
typedef uint16_t logVarId_t;
logVarId_t logGetVarId(const char *group, const char *name);
float logGetFloat(logVarId_t varid);
#define PARAM_FLOAT 0
#define PARAM_UINT8 1
#define LOG_UINT8 0
#define LOG_UINT16 1
#define LOG_UINT32 2
/* the groups become functions listing their variables (address, name, type code), in
 * order; names and types may be NULL */
#define PARAM_GROUP_START(NAME) \
    int cfo_host_param_##NAME(void **out, const char **names, int *types) { int n = 0;
#define PARAM_ADD(TYPE, NAME, ADDRESS) \
    if (names) { names[n] = #NAME; } \
    if (types) { types[n] = (TYPE); } \
    out[n++] = (void *)(ADDRESS);
#define PARAM_GROUP_STOP(NAME) return n; }
#define LOG_GROUP_START(NAME) \
    int cfo_host_log_##NAME(void **out, const char **names, int *types) { int n = 0;
#define LOG_ADD(TYPE, NAME, ADDRESS) PARAM_ADD(TYPE, NAME, ADDRESS)
#define LOG_GROUP_STOP(NAME) return n; }

/* debug, clock */
#define DEBUG_PRINT(...) ((void)0)
uint64_t usecTimestamp(void);

void appMain(void);

/* the test double's own controls (cfo_host_firmware.c) */
TickType_t cfo_host_run(TickType_t until);
int cfo_host_push_packet(const void *data, size_t length);
void cfo_host_shutdown(void);

#endif /* CFO_HOST_FIRMWARE_H */
