/* board.c -- board file of nhmpc-codegen (not generated code) for the MPS2 AN500 under
 * qemu-system-arm: the NH_CLOCK hook on the CMSDK APB timer 0, the instruction count, the
 * controller's block, the semihosting command line (argv) and the exit report.  See
 * nh_board.h.  Board state (the timer's last reading, the block's size) lives here, not in
 * the controller. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "nh_board.h"

extern char end[];                                   /* mps2_an500.ld: start of the heap */
extern uint32_t __nh_stack_top[], __nh_stack_limit[];
void initialise_monitor_handles(void);               /* librdimon: stdin/stdout/stderr */
void *_sbrk(ptrdiff_t incr);                         /* librdimon: newlib's heap */
int main(int argc, char **argv);
void nh_board_start(void);

/* CMSDK APB timer 0 (MPS2 AN500 memory map): CTRL bit 0 enables, VALUE counts down at
 * 25 MHz and reloads from RELOAD after 0 */
#define NH_TIMER0_CTRL   (*(volatile uint32_t *)0x40000000u)
#define NH_TIMER0_VALUE  (*(volatile uint32_t *)0x40000004u)
#define NH_TIMER0_RELOAD (*(volatile uint32_t *)0x40000008u)

#define NH_STACK_PAINT 0x5AA5C33Cu                   /* as startup.c paints it */
#define NH_CALIBRATION_LOOP 500000u                  /* iterations of a 2-instruction loop */

static uint32_t nh_board_last_;                      /* the timer's last reading */
static unsigned long long nh_board_ticks_;           /* ticks since start-up */
static size_t nh_board_work_bytes_;
static unsigned long long nh_board_calibration_;

/* ticks since start-up; the 32-bit counter wraps after 171 s of the board's clock, far more
 * than the runtime lets pass between two readings (it reads the clock every iteration) */
static unsigned long long nh_board_ticks(void)
{
    uint32_t now = NH_TIMER0_VALUE;
    nh_board_ticks_ += (uint32_t)(nh_board_last_ - now);    /* counts down, modulo 2^32 */
    nh_board_last_ = now;
    return nh_board_ticks_;
}

double nh_board_clock(void)
{
    return (double)nh_board_ticks() / (double)NH_BOARD_TICK_HZ;
}

unsigned long long nh_board_instructions(void)
{
    return nh_board_ticks() * NH_BOARD_INSTRUCTIONS_PER_TICK;
}

void *nh_board_work(size_t bytes)
{
    char *top = (char *)__nh_stack_limit, *heap = (char *)_sbrk(0);
    size_t need = (bytes + 15u) / 16u * 16u;
    /* leave newlib's heap 16 KiB to grow (stdio buffers, printf's number conversion) */
    if (heap == (char *)-1 || (size_t)(top - heap) < need + 16384u) return NULL;
    nh_board_work_bytes_ = bytes;
    return top - need;
}

/* the instructions a loop of 2 x NH_CALIBRATION_LOOP instructions is counted as (plus the
 * few of the two clock readings): checks the 40-instructions-per-tick conversion */
static unsigned long long nh_board_calibrate(void)
{
    uint32_t n = NH_CALIBRATION_LOOP;
    unsigned long long t0 = nh_board_instructions();
    __asm volatile ("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
    return nh_board_instructions() - t0;
}

/* at exit, on stderr: what the firmware used of the RAM, and the calibration */
static void nh_board_report(void)
{
    const uint32_t *p = __nh_stack_limit;
    size_t stack_bytes = (size_t)((char *)__nh_stack_top - (char *)__nh_stack_limit);
    size_t heap_bytes = (size_t)((char *)_sbrk(0) - end);
    while (p < __nh_stack_top && *p == NH_STACK_PAINT) ++p;
    fprintf(stderr, "# board mps2_an500: work_bytes %lu stack_used %lu stack_reserved %lu "
            "heap_bytes %lu calibration %llu/%lu instructions\n",
            (unsigned long)nh_board_work_bytes_, (unsigned long)((char *)__nh_stack_top - (char *)p),
            (unsigned long)stack_bytes, (unsigned long)heap_bytes, nh_board_calibration_,
            2ul * NH_CALIBRATION_LOOP);
}

/* semihosting SYS_GET_CMDLINE (0x15): qemu's -semihosting-config arg=...,arg=... joined by
 * spaces, the first the program's name */
static int nh_board_cmdline(char *buf, int size)
{
    struct { char *buf; int size; } block;
    register uint32_t r0 __asm("r0") = 0x15u;
    register void *r1 __asm("r1") = &block;
    block.buf = buf;
    block.size = size;
    __asm volatile ("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0 == 0 ? block.size : -1;
}

#define NH_MAX_ARGS 16

void nh_board_start(void)
{
    static char line[512];
    static char *argv[NH_MAX_ARGS + 1];
    char *p;
    int argc = 0, n;
    NH_TIMER0_CTRL = 0;
    NH_TIMER0_RELOAD = 0xFFFFFFFFu;
    NH_TIMER0_VALUE = 0xFFFFFFFFu;
    NH_TIMER0_CTRL = 1u;
    nh_board_last_ = NH_TIMER0_VALUE;
    initialise_monitor_handles();
    nh_board_calibration_ = nh_board_calibrate();
    atexit(nh_board_report);
    n = nh_board_cmdline(line, (int)sizeof line - 1);
    if (n < 0) n = 0;
    line[n] = '\0';
    for (p = strtok(line, " "); p != NULL && argc < NH_MAX_ARGS; p = strtok(NULL, " "))
        argv[argc++] = p;
    argv[argc] = NULL;
    exit(main(argc, argv));
}
