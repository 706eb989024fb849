/* Host test driver (an executable, for the sanitizer build): reads commands from stdin and
 * writes results to stdout, all little-endian int32 records:
 *   0 a0 a1 a2 a3  -> step; writes dac0..dac3
 *   1 index        -> amb_ctrl_set_notch; writes its return code
 *   2              -> amb_ctrl_init; writes nothing
 *   3 n            -> n steps of bench load, for callgrind; writes nothing
 *   4 speed_rpm    -> amb_ctrl_set_speed; writes its return code
 */
#include <stdio.h>
#include "amb_ctrl.h"

static amb_ctrl_t ctrl;

static int read_i32(int32_t *v) { return fread(v, sizeof *v, 1u, stdin) == 1u; }

int main(void)
{
    int32_t op;
    amb_ctrl_init(&ctrl);
    while (read_i32(&op)) {
        if (op == 0) {
            int32_t adc[AMB_N_CHANNELS];
            int32_t dac[AMB_N_CHANNELS];
            if (fread(adc, sizeof adc[0], AMB_N_CHANNELS, stdin) != AMB_N_CHANNELS) {
                return 3;
            }
            amb_ctrl_step(&ctrl, adc, dac);
            if (fwrite(dac, sizeof dac[0], AMB_N_CHANNELS, stdout) != AMB_N_CHANNELS) {
                return 4;
            }
        } else if (op == 1) {
            int32_t idx;
            int32_t rc;
            if (!read_i32(&idx)) {
                return 3;
            }
            rc = (int32_t)amb_ctrl_set_notch(&ctrl, (uint32_t)idx);
            if (fwrite(&rc, sizeof rc, 1u, stdout) != 1u) {
                return 4;
            }
        } else if (op == 4) {
            int32_t rpm;
            int32_t rc;
            if (!read_i32(&rpm)) {
                return 3;
            }
            rc = (int32_t)amb_ctrl_set_speed(&ctrl, rpm);
            if (fwrite(&rc, sizeof rc, 1u, stdout) != 1u) {
                return 4;
            }
        } else if (op == 2) {
            amb_ctrl_init(&ctrl);
        } else if (op == 3) {
            int32_t n;
            int32_t k;
            int32_t adc[AMB_N_CHANNELS] = {0, 0, 0, 0};
            int32_t dac[AMB_N_CHANNELS];
            if (!read_i32(&n)) {
                return 3;
            }
            for (k = 0; k < n; ++k) {
                adc[k & 3] = (int32_t)(((k % 20001) * 7919) % 20001) - 10000;
                amb_ctrl_step(&ctrl, adc, dac);
            }
        } else {
            return 2;
        }
    }
    return 0;
}
