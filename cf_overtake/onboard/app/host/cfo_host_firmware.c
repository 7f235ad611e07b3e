/*
 * cfo_host_firmware.c - the test double of the firmware for cfo_app.c on the host.
 *
 * appMain runs in its own thread, as in the firmware's app task; Python advances it
 * with cfo_host_run(ticks): the app runs until vTaskDelayUntil would pass that tick,
 * then waits. The estimate, the app-channel packets and the sent setpoints are plain
 * variables Python sets and reads through ctypes.
 */
#include <pthread.h>
#include <string.h>

#include "cfo_host_firmware.h"

#define CFO_HOST_QUEUE 64
#define CFO_HOST_PACKET 30 /* APPCHANNEL_MTU */

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t wake_app = PTHREAD_COND_INITIALIZER;
static pthread_cond_t app_waiting = PTHREAD_COND_INITIALIZER;
static pthread_t app_thread;
static int started;
static int waiting;
static int stopping;
static TickType_t tick_now;
static TickType_t run_until;

/* the tick the app waits for next (ms): Python runs it no earlier */
TickType_t cfo_host_next_wake;

/* what Python sets */
float cfo_host_estimate[16]; /* x y z vx vy vz qw qx qy qz gyro x y z (deg/s) */
static uint8_t queue[CFO_HOST_QUEUE][CFO_HOST_PACKET];
static size_t queue_len[CFO_HOST_QUEUE];
static int queue_head, queue_count;

/* what Python reads */
setpoint_t cfo_host_setpoint;
uint32_t cfo_host_setpoints;
uint32_t cfo_host_relaxed;

static const char *const names[] = {"stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
    "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz", "stateEstimate.qw",
    "stateEstimate.qx", "stateEstimate.qy", "stateEstimate.qz", "gyro.x", "gyro.y", "gyro.z"};

TickType_t xTaskGetTickCount(void)
{
    return tick_now;
}

void vTaskDelayUntil(TickType_t *previous_wake, TickType_t increment)
{
    pthread_mutex_lock(&lock);
    *previous_wake += increment;
    cfo_host_next_wake = *previous_wake;
    while (*previous_wake > run_until) { /* wait for Python to allow more ticks */
        waiting = 1;
        pthread_cond_signal(&app_waiting);
        if (stopping) { /* cfo_host_shutdown: the app's task ends here */
            pthread_mutex_unlock(&lock);
            pthread_exit(NULL);
        }
        pthread_cond_wait(&wake_app, &lock);
    }
    waiting = 0;
    tick_now = *previous_wake;
    pthread_mutex_unlock(&lock);
}

size_t appchannelReceiveDataPacket(void *buffer, size_t max_length, int timeout_ms)
{
    size_t n = 0;
    (void)timeout_ms;
    pthread_mutex_lock(&lock);
    if (queue_count > 0) {
        n = queue_len[queue_head] < max_length ? queue_len[queue_head] : max_length;
        memcpy(buffer, queue[queue_head], n);
        queue_head = (queue_head + 1) % CFO_HOST_QUEUE;
        queue_count--;
    }
    pthread_mutex_unlock(&lock);
    return n;
}

void commanderSetSetpoint(setpoint_t *setpoint, int priority)
{
    (void)priority;
    setpoint->timestamp = tick_now;
    cfo_host_setpoint = *setpoint;
    cfo_host_setpoints++;
}

void commanderRelaxPriority(void)
{
    cfo_host_relaxed++;
}

logVarId_t logGetVarId(const char *group, const char *name)
{
    char full[64];
    logVarId_t i;
    strncpy(full, group, sizeof(full) - 1);
    full[sizeof(full) - 1] = '\0';
    strncat(full, ".", sizeof(full) - strlen(full) - 1);
    strncat(full, name, sizeof(full) - strlen(full) - 1);
    for (i = 0; i < sizeof(names) / sizeof(names[0]); i++) {
        if (strcmp(full, names[i]) == 0) {
            return i;
        }
    }
    return 0xffffu;
}

float logGetFloat(logVarId_t varid)
{
    return varid < 16 ? cfo_host_estimate[varid] : 0.0f;
}

uint64_t usecTimestamp(void)
{
    return (uint64_t)tick_now * 1000u;
}

int cfo_host_push_packet(const void *data, size_t length)
{
    int ok = 0;
    pthread_mutex_lock(&lock);
    if (queue_count < CFO_HOST_QUEUE && length <= CFO_HOST_PACKET) {
        int tail = (queue_head + queue_count) % CFO_HOST_QUEUE;
        memcpy(queue[tail], data, length);
        queue_len[tail] = length;
        queue_count++;
        ok = 1;
    }
    pthread_mutex_unlock(&lock);
    return ok;
}

static void *cfo_host_app(void *unused)
{
    (void)unused;
    appMain();
    return NULL;
}

/* Let the app run up to tick `until` (ms) and return once it waits past it. */
TickType_t cfo_host_run(TickType_t until)
{
    pthread_mutex_lock(&lock);
    run_until = until;
    if (!started) {
        started = 1;
        pthread_mutex_unlock(&lock);
        pthread_create(&app_thread, NULL, cfo_host_app, NULL);
        pthread_mutex_lock(&lock);
    } else {
        waiting = 0;
        pthread_cond_signal(&wake_app);
    }
    while (!waiting) {
        pthread_cond_wait(&app_waiting, &lock);
    }
    pthread_mutex_unlock(&lock);
    return tick_now;
}

/* End the app's thread (it leaves at its next wait) and join it; the library's state
 * is spent: load a fresh copy for another run. */
void cfo_host_shutdown(void)
{
    int joinable;
    pthread_mutex_lock(&lock);
    stopping = 1;
    joinable = started;
    pthread_cond_signal(&wake_app);
    pthread_mutex_unlock(&lock);
    if (joinable) {
        pthread_join(app_thread, NULL);
    }
}
