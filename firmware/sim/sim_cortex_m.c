/* What the emulated Cortex-M boards share: the time base, then the simulated gimbals at
 * rest mid-travel (firmware/sim). Not freestanding: it uses math.h's NAN. */
#include <math.h>

#include "cm.h"
#include "hal.h"
#include "sim_gimbal.h"

void cm_sim_board_init(uint32_t cpu_hz)
{
    cm_time_init(cpu_hz);
    const double mid[HAL_AXES] = {NAN, NAN};
    const char *why;
    if (sim_init(mid, hal_time_us(), &why)) Default_Handler();
}
