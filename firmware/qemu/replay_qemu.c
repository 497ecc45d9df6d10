/* The replay on an emulated STM32F405 (QEMU's netduinoplus2 board, Cortex-M4F).
 *
 *     make -C firmware qemu
 *     (cd DIR && qemu-system-arm -M netduinoplus2 -nographic -semihosting \
 *          -icount shift=0 -kernel .../build/qemu/replay.elf)
 *
 * The same core objects as the firmware, compiled with the firmware's flags,
 * run the replay of DIR/replay_in.bin and write DIR/replay_out.bin through ARM
 * semihosting (no board peripherals are touched). tools/firmware_replay.py
 * writes the input and reads the output; tests/test_firmware.py requires the
 * results to be bit-identical to the host build's, which shows that the
 * target's float32 code computes what the host build computes.
 *
 * With -icount shift=0 QEMU advances its virtual clock by 1 ns per executed
 * instruction, and SysTick counts that clock; a calibration block of nops
 * turns SysTick ticks into instructions, so each record also carries how many
 * instructions sc_step executed in that cycle (+-1 tick of resolution).
 *
 * replay_in.bin (little-endian): "TWRP", u32 n_table, u32 loop, u32 n_counts,
 * f32 table[n_table], u16 counts[n_counts].
 * replay_out.bin: per cycle u32 cs, f32 mc, f32 tkp, f32 tki, i32 slip, u32 instructions.
 */
#include <stdint.h>
#include <string.h>

#include "as5048a.h"
#include "sequence_controller.h"
#include "stm32f405.h"

/* ---- ARM semihosting (ARM DUI 0471, "Semihosting operations") ----------------------- */
static int semihost(int op, void *arg)
{
    register int r0 __asm__("r0") = op;
    register void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static int sh_open(const char *name, int mode)
{
    uint32_t a[3] = {(uint32_t)(uintptr_t)name, (uint32_t)mode, (uint32_t)strlen(name)};
    return semihost(0x01, a); /* SYS_OPEN */
}

static int sh_read(int fd, void *buf, uint32_t n)
{
    uint32_t a[3] = {(uint32_t)fd, (uint32_t)(uintptr_t)buf, n};
    return (int)n - semihost(0x06, a); /* SYS_READ returns the bytes NOT read */
}

static void sh_write(int fd, const void *buf, uint32_t n)
{
    uint32_t a[3] = {(uint32_t)fd, (uint32_t)(uintptr_t)buf, n};
    (void)semihost(0x05, a); /* SYS_WRITE */
}

static void sh_close(int fd)
{
    uint32_t a[1] = {(uint32_t)fd};
    (void)semihost(0x02, a);
}

static void sh_exit(int ok)
{
    (void)semihost(0x18, (void *)(uintptr_t)(ok ? 0x20026u : 0x20023u)); /* ApplicationExit / RunTimeError */
    for (;;)
        ;
}

void board_motor_off(void) {} /* startup.c's fault path; no motor here */

/* ---- SysTick as an instruction counter under -icount ------------------------------------ */
static uint32_t systick(void)
{
    return SYSTICK->VAL; /* counts down */
}

static float ticks_per_instruction(void)
{
    uint32_t a = systick();
    __asm__ volatile(".rept 4000\n nop\n .endr" ::: "memory");
    uint32_t b = systick();
    return (float)((a - b) & 0xFFFFFFu) / 4000.0f;
}

static float table[16384];
static uint16_t counts[2048];
typedef struct {
    uint32_t cs;
    float mc, tkp, tki;
    int32_t slip;
    uint32_t instructions;
} record;
static record out[2048];

int main(void)
{
    SYSTICK->LOAD = 0xFFFFFFu;
    SYSTICK->VAL = 0;
    SYSTICK->CTRL = 5u; /* enable, processor clock, no interrupt */
    float tpi = ticks_per_instruction();
    int in = sh_open("replay_in.bin", 1 /* rb */), o = sh_open("replay_out.bin", 5 /* wb */);
    uint32_t head[4];
    if (in < 0 || o < 0 || sh_read(in, head, 16) != 16 || memcmp(head, "TWRP", 4) != 0 || head[1] > 16384u)
        sh_exit(0);
    uint32_t n_table = head[1], loop = head[2], n_counts = head[3];
    if (sh_read(in, table, 4 * n_table) != (int)(4 * n_table))
        sh_exit(0);
    ControllerParams p;
    sc_default_params(&p);
    SequenceController sc;
    if (!sc_init(&sc, &p, table, n_table, loop != 0))
        sh_exit(0);
    uint32_t done_n = 0;
    while (done_n < n_counts && !sc.done) {
        uint32_t chunk = n_counts - done_n < 2048u ? n_counts - done_n : 2048u;
        if (sh_read(in, counts, 2 * chunk) != (int)(2 * chunk))
            sh_exit(0);
        uint32_t k = 0;
        for (; k < chunk && !sc.done; k++) {
            float cp = as5048a_angle_rad(counts[k]);
            uint32_t a = systick();
            float mc = sc_step(&sc, cp);
            uint32_t b = systick();
            out[k] = (record){sc.cs, mc, sc.tkp, sc.tki, sc_slip_cycles(&sc),
                              (uint32_t)((float)((a - b) & 0xFFFFFFu) / tpi + 0.5f)};
        }
        sh_write(o, out, k * (uint32_t)sizeof(record));
        done_n += chunk;
    }
    sh_close(in);
    sh_close(o);
    sh_exit(1);
    return 0;
}
