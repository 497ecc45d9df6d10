/* Replay encoder readings through the C sequence controller (host build).
 *
 *     build/host/replay [--loop] TABLE.csv ENCODER.csv > OUT.csv
 *
 * TABLE.csv: a header naming a column angle_rad (a run folder's profile.csv
 * works), one target position per 10 ms step; parsed with strtof, so each
 * value becomes the float32 the firmware would hold.
 * ENCODER.csv: a header naming a column count, one AS5048A count (0..16383)
 * per control cycle.
 * OUT.csv: cycle,step_index,command,tkp,tki,slip_cycles, one row per cycle,
 * step_index being cs after the cycle (as twin.simulate.run_loop's trace).
 * It stops at the end of the readings or when the controller is done
 * (the end of the table without --loop), like the firmware.
 *
 * Parameters: the generated header's (assets/params), as on the board.
 * tools/firmware_replay.py runs the Python port on the same files.
 * Exit status 2 with one line on stderr for bad input.
 */
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "as5048a.h"
#include "sequence_controller.h"

static void die(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fputs("replay: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    exit(2);
}

/* Growable column of text fields from one named CSV column. */
typedef struct {
    char **v;
    size_t n, cap;
} column;

static void push(column *c, const char *s)
{
    if (c->n == c->cap) {
        c->cap = c->cap ? 2 * c->cap : 4096;
        c->v = realloc(c->v, c->cap * sizeof *c->v);
        if (!c->v)
            die("out of memory");
    }
    c->v[c->n] = strdup(s);
    if (!c->v[c->n])
        die("out of memory");
    c->n++;
}

/* Split line in place on commas (no quoting: the inputs are numeric CSVs). */
static size_t split(char *line, char **fields, size_t max)
{
    size_t n = 0;
    char *p = line;
    line[strcspn(line, "\r\n")] = '\0';
    while (n < max) {
        fields[n++] = p;
        char *comma = strchr(p, ',');
        if (!comma)
            break;
        *comma = '\0';
        p = comma + 1;
    }
    return n;
}

static column read_column(const char *path, const char *name)
{
    FILE *f = fopen(path, "r");
    if (!f)
        die("%s: cannot open (%s)", path, strerror(errno));
    static char line[65536];
    char *fields[256];
    column c = {0};
    if (!fgets(line, sizeof line, f))
        die("%s: empty file", path);
    size_t nf = split(line, fields, 256), col = nf;
    for (size_t i = 0; i < nf; i++)
        if (strcmp(fields[i], name) == 0)
            col = i;
    if (col == nf)
        die("%s: no column named %s in the header", path, name);
    unsigned long row = 1;
    while (fgets(line, sizeof line, f)) {
        row++;
        if (line[0] == '\n' || line[0] == '\r' || line[0] == '\0')
            continue;
        nf = split(line, fields, 256);
        if (col >= nf)
            die("%s: line %lu has no field %zu", path, row, col + 1);
        push(&c, fields[col]);
    }
    fclose(f);
    return c;
}

int main(int argc, char **argv)
{
    bool loop = false;
    int a = 1;
    if (a < argc && strcmp(argv[a], "--loop") == 0) {
        loop = true;
        a++;
    }
    if (argc - a != 2) {
        fputs("usage: replay [--loop] TABLE.csv ENCODER.csv > OUT.csv\n", stderr);
        return 2;
    }
    column tcol = read_column(argv[a], "angle_rad");
    column ecol = read_column(argv[a + 1], "count");
    float *tps = malloc((tcol.n ? tcol.n : 1) * sizeof *tps);
    if (!tps)
        die("out of memory");
    for (size_t i = 0; i < tcol.n; i++) {
        char *end;
        tps[i] = strtof(tcol.v[i], &end);
        if (end == tcol.v[i] || *end != '\0')
            die("%s: angle_rad row %zu is not a number: '%s'", argv[a], i + 1, tcol.v[i]);
    }
    ControllerParams p;
    sc_default_params(&p);
    SequenceController sc;
    if (tcol.n > UINT32_MAX || !sc_init(&sc, &p, tps, (uint32_t)tcol.n, loop))
        die("%s: the controller needs a table of at least 2 target positions", argv[a]);
    printf("cycle,step_index,command,tkp,tki,slip_cycles\n");
    for (size_t k = 0; k < ecol.n && !sc.done; k++) {
        char *end;
        long count = strtol(ecol.v[k], &end, 10);
        if (end == ecol.v[k] || *end != '\0' || count < 0 || count >= (long)AS5048A_COUNTS)
            die("%s: count row %zu is not a count in 0..16383: '%s'", argv[a + 1], k + 1, ecol.v[k]);
        float cp = as5048a_angle_rad((uint16_t)count);
        float mc = sc_step(&sc, cp);
        /* %.9g: float32 round-trips through 9 significant digits. */
        printf("%zu,%lu,%.9g,%.9g,%.9g,%ld\n", k, (unsigned long)sc.cs, (double)mc, (double)sc.tkp, (double)sc.tki,
               (long)sc_slip_cycles(&sc));
    }
    return 0;
}
