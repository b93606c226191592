/*
 * The C baseline of bench/bench_vs_c.py: a raw device->host SCIP 2.0 byte
 * stream (MD/ME replies) in, Player ranger log lines out, written the way
 * Player's writelog does it: one fprintf per value and an fflush per line.
 *
 * A reply is the lines up to an empty line. Only MD/ME scan replies with
 * status "99" are logged; one whose timestamp or data line fails its
 * checksum, or whose data is not whole 3-character values, is counted bad
 * and skipped. Times start at 1e9 s and advance 25 ms per scan (the bench
 * compares values, not times).
 *
 * usage: writelog_baseline RAWFILE OUTLOG     prints "scans N bad M"
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { MAX_LINES = 4096 };

struct line {
    const unsigned char *text;
    size_t len;
};

/* SCIP's checksum: the low 6 bits of the byte sum, offset into printable ASCII. */
static int scip_sum(const unsigned char *p, size_t n)
{
    unsigned total = 0;
    while (n--)
        total += *p++;
    return (int)((total & 0x3F) + 0x30);
}

static int sum_ok(const struct line *l)
{
    return l->len >= 2 && scip_sum(l->text, l->len - 1) == l->text[l->len - 1];
}

static void write_head(FILE *out, double t, unsigned subtype, size_t count)
{
    fprintf(out, "%014.3f %u %u %s %02u %03u %03u ", t, 16777343u, 6665u, "ranger", 0u, 1u,
            subtype);
    fprintf(out, "%04d ", (int)count);
}

/* Reads all of ``path`` into a new buffer; returns NULL (after a message) on failure. */
static unsigned char *slurp(const char *path, size_t *size)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        perror(path);
        return NULL;
    }
    size_t cap = 1 << 20, used = 0;
    unsigned char *buf = malloc(cap);
    for (;;) {
        if (used == cap) {
            cap *= 2;
            buf = realloc(buf, cap);
        }
        size_t got = fread(buf + used, 1, cap - used, f);
        if (got == 0)
            break;
        used += got;
    }
    if (ferror(f)) {
        perror(path);
        fclose(f);
        free(buf);
        return NULL;
    }
    fclose(f);
    *size = used;
    return buf;
}

/* Logs one reply; returns 1 for a logged scan, -1 for a bad one, 0 for anything else. */
static int log_reply(FILE *out, const struct line *lines, int n, double t, unsigned char *data,
                     long *values)
{
    if (n < 3 || lines[0].len < 15 || lines[0].text[0] != 'M')
        return 0;
    char kind = (char)lines[0].text[1];
    if (kind != 'D' && kind != 'E')
        return 0;
    const struct line *status = &lines[1];
    if (status->len != 3 || memcmp(status->text, "99", 2) != 0 || !sum_ok(status))
        return 0;
    if (lines[2].len != 5 || !sum_ok(&lines[2]))
        return -1;
    size_t used = 0;
    for (int k = 3; k < n; k++) {
        if (!sum_ok(&lines[k]))
            return -1;
        memcpy(data + used, lines[k].text, lines[k].len - 1);
        used += lines[k].len - 1;
    }
    if (used % 3)
        return -1;
    size_t count = used / 3;
    for (size_t k = 0; k < count; k++) {
        const unsigned char *c = data + 3 * k;
        values[k] = ((long)(c[0] - 0x30) << 12) | ((long)(c[1] - 0x30) << 6) | (c[2] - 0x30);
    }
    size_t stride = kind == 'E' ? 2 : 1, steps = count / stride;
    write_head(out, t, 1, steps);
    for (size_t k = 0; k < steps; k++)
        fprintf(out, "%.3f ", values[k * stride] / 1000.0);
    fprintf(out, "\n");
    fflush(out);
    if (kind == 'E') {
        write_head(out, t, 3, steps);
        for (size_t k = 0; k < steps; k++)
            fprintf(out, "%.3f ", (double)values[k * 2 + 1]);
        fprintf(out, "\n");
        fflush(out);
    }
    return 1;
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s RAWFILE OUTLOG\n", argv[0]);
        return 2;
    }
    size_t size;
    unsigned char *buf = slurp(argv[1], &size);
    if (!buf)
        return 2;
    FILE *out = fopen(argv[2], "w");
    if (!out) {
        perror(argv[2]);
        return 2;
    }
    /* a reply's data is never longer than the reply itself */
    unsigned char *data = malloc(size + 1);
    long *values = malloc(sizeof(long) * (size / 3 + 1));
    struct line lines[MAX_LINES];
    long scans = 0, bad = 0;
    double t = 1.0e9;
    const unsigned char *p = buf, *end = buf + size;
    while (p < end) {
        int n = 0;
        while (p < end) {
            const unsigned char *nl = memchr(p, '\n', (size_t)(end - p));
            if (!nl)
                nl = end;
            size_t len = (size_t)(nl - p);
            const unsigned char *text = p;
            p = nl < end ? nl + 1 : end;
            if (len == 0)
                break; /* the empty line that ends a reply */
            if (n < MAX_LINES)
                lines[n++] = (struct line){text, len};
        }
        int got = log_reply(out, lines, n, t + 0.025, data, values);
        if (got > 0) {
            t += 0.025;
            scans++;
        } else if (got < 0) {
            bad++;
        }
    }
    if (fclose(out) != 0) {
        perror(argv[2]);
        return 1;
    }
    printf("scans %ld bad %ld\n", scans, bad);
    free(buf);
    free(data);
    free(values);
    return 0;
}
