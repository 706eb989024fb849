/* amb_biquad: state reset (the kernel is inline in amb_biquad.h). */
#include "amb_ctrl.h"

void amb_biquad_reset(int32_t *z1, int32_t *z2, uint32_t n_nodes)
{
    uint32_t k;
    for (k = 0u; k < n_nodes; ++k) {
        z1[k] = 0;
        z2[k] = 0;
    }
}
