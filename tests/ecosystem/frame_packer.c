/* Packs TORQUE_COMMAND and ENCODER_FEEDBACK with cantools-generated C plus an E2E CRC-8,
 * for the byte-for-byte comparison against the Python codec (tests/ecosystem).
 * stdin lines:  T counter echo joint1 joint2 enable   |   E counter wd fault lock c1 c2
 * stdout: the 8 frame bytes in hex, one line per input line. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include "uwarm.h"

static uint8_t crc8_j1850(uint16_t data_id, const uint8_t *p, size_t n) {
    uint8_t crc = 0xFF;
    uint8_t id[2] = {(uint8_t)(data_id & 0xFF), (uint8_t)(data_id >> 8)};
    for (size_t k = 0; k < 2 + n; k++) {
        crc ^= k < 2 ? id[k] : p[k - 2];
        for (int b = 0; b < 8; b++)
            crc = (uint8_t)((crc & 0x80) ? (crc << 1) ^ 0x1D : crc << 1);
    }
    return (uint8_t)(crc ^ 0xFF);
}

/* clamp to the DBC range, then round half to even like Python's round() */
static double raw_of(double v, double lo, double hi, double scale) {
    if (v != v) v = 0.0;
    if (v < lo) v = lo;
    if (v > hi) v = hi;
    return nearbyint(v / scale);
}

static void print_frame(const uint8_t *d) {
    for (int i = 0; i < 8; i++) printf("%02x", d[i]);
    printf("\n");
}

int main(void) {
    char kind;
    while (scanf(" %c", &kind) == 1) {
        uint8_t d[8];
        memset(d, 0, sizeof d);
        if (kind == 'T') {
            double counter, echo, j1, j2, en;
            if (scanf("%lf %lf %lf %lf %lf", &counter, &echo, &j1, &j2, &en) != 5) return 2;
            struct uwarm_torque_command_t m;
            memset(&m, 0, sizeof m);
            m.torque_cmd_counter = (uint8_t)raw_of(counter, 0, 15, 1);
            m.torque_cmd_echo_counter = (uint8_t)raw_of(echo, 0, 15, 1);
            m.torque_cmd_joint1 = (int16_t)raw_of(j1, -60, 60, 0.002);
            m.torque_cmd_joint2 = (int16_t)raw_of(j2, -60, 60, 0.002);
            m.torque_cmd_enable = (uint8_t)raw_of(en, 0, 1, 1);
            if (uwarm_torque_command_pack(d, &m, sizeof d) != 8) return 3;
            d[0] = crc8_j1850(4352, d + 1, 7);
        } else if (kind == 'E') {
            double counter, wd, fault, lock, lag, c1, c2;
            if (scanf("%lf %lf %lf %lf %lf %lf %lf", &counter, &wd, &fault, &lock, &lag, &c1,
                      &c2) != 7)
                return 2;
            struct uwarm_encoder_feedback_t m;
            memset(&m, 0, sizeof m);
            m.encoder_counter = (uint8_t)raw_of(counter, 0, 15, 1);
            m.encoder_watchdog_tripped = (uint8_t)raw_of(wd, 0, 1, 1);
            m.encoder_plant_fault = (uint8_t)raw_of(fault, 0, 1, 1);
            m.encoder_lockstep = (uint8_t)raw_of(lock, 0, 1, 1);
            m.encoder_lagging = (uint8_t)raw_of(lag, 0, 1, 1);
            m.encoder_joint1 = (int32_t)raw_of(c1, -8388607, 8388607, 1);
            m.encoder_joint2 = (int32_t)raw_of(c2, -8388607, 8388607, 1);
            if (uwarm_encoder_feedback_pack(d, &m, sizeof d) != 8) return 3;
            d[0] = crc8_j1850(4353, d + 1, 7);
        } else {
            return 2;
        }
        print_frame(d);
    }
    return 0;
}
