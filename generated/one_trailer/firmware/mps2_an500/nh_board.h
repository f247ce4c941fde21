/* nh_board.h -- board file of nhmpc-codegen (not generated code) for the Arm MPS2 AN500
 * (Cortex-M7 with the double-precision FPU) as qemu-system-arm -M mps2-an500 models it.
 *
 * What `make firmware` links around the controller: startup.c (vector table, reset handler
 * that enables the FPU, copies .data and zeroes .bss), board.c (the clock, the controller's
 * block, the semihosting command line), mps2_an500.ld (the memory map).  <name>_demo.c,
 * compiled with -DNH_FIRMWARE, includes this header; <name>.c gets -DNH_CLOCK=nh_board_clock.
 *
 * The clock is the CMSDK APB timer 0 (0x40000000), a 32-bit down-counter at the board's
 * SYSCLK of 25 MHz: one tick is 40 ns.  Under `qemu-system-arm -icount shift=0` qemu's virtual
 * clock advances exactly 1 ns per executed instruction, so one tick is 40 instructions:
 * nh_board_instructions() counts instructions with a resolution of 40 (the start-up
 * calibration checks this on a loop of known length, see nh_board_calibration).  Without
 * -icount the virtual clock follows the host's wall clock and the count means nothing. */
#ifndef NH_BOARD_H
#define NH_BOARD_H

#include <stddef.h>

#define NH_BOARD_TICK_HZ 25000000ULL          /* SYSCLK of the MPS2 FPGA images */
#define NH_BOARD_INSTRUCTIONS_PER_TICK 40ULL  /* 1 ns per instruction under -icount shift=0 */

/* seconds of the board's clock since start-up: the runtime's NH_CLOCK hook (deadline,
 * stats.solve_ms); under -icount shift=0 this is instructions x 1 ns */
double nh_board_clock(void);

/* instructions executed since start-up (-icount shift=0), in steps of 40 */
unsigned long long nh_board_instructions(void);

/* the controller's block: `bytes` (<name>_work_size()) of RAM just below the stack, or NULL
 * when they do not fit beside .data, .bss and the heap; reported at exit */
void *nh_board_work(size_t bytes);

#endif
