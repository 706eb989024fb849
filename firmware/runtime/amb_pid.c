/* amb_pid: state reset (the step is inline in amb_pid.h). */
#include "amb_ctrl.h"

void amb_pid_reset(amb_pid_state_t *s)
{
    s->integ = 0;
    s->w1 = 0;
}
