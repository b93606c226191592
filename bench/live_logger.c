/*
 * The C live logger of bench/bench_live.py: a Hokuyo SCIP 2.0 ME stream from
 * a serial port (or pty) to Player ranger log lines, written the way Player's
 * driver and writelog do it: poll() before every read, a reply is the lines
 * up to an empty line, every line's checksum is checked, one fprintf per
 * value and an fflush per line.
 *
 * It sends QT, waits for the port to go quiet, then ME (steps 0..1080, all
 * scans, forever) and logs every "99" scan reply: one ranges line and one
 * intensities line. A reply whose checksums fail is counted bad and skipped.
 * After DURATION seconds it sends QT and writes, per logged scan, the
 * monotonic seconds at which the read that completed the reply returned and
 * at which its lines had been flushed ("ARRIVAL WRITTEN"), as the Python
 * logger does with RANGER_DRIVER_LATENCY_LOG.
 *
 * usage: live_logger PORT OUTLOG LATENCYFILE DURATION   prints "scans N bad M"
 */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

enum { BUF = 1 << 17, MAX_STEPS = 1081, MAX_SCANS = 1 << 16 };

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static double wall_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* SCIP's checksum: the low 6 bits of the byte sum, offset into printable ASCII. */
static int scip_sum(const unsigned char *p, size_t n)
{
    unsigned total = 0;
    while (n--)
        total += *p++;
    return (int)((total & 0x3F) + 0x30);
}

static int line_ok(const unsigned char *p, size_t n)
{
    return n >= 2 && p[n - 1] == scip_sum(p, n - 1);
}

static void send_command(int fd, const char *cmd)
{
    size_t n = strlen(cmd);
    if (write(fd, cmd, n) != (ssize_t)n)
        perror("write");
}

/* Decode one reply [p, p+n) (without its final empty line); 1 if it was a logged scan. */
static int log_reply(FILE *out, const unsigned char *p, size_t n, int *bad)
{
    static unsigned char data[BUF];
    static long ranges[MAX_STEPS], intens[MAX_STEPS];
    const unsigned char *end = p + n, *line = p;
    size_t got = 0;
    int index = 0;
    while (line < end) {
        const unsigned char *nl = memchr(line, '\n', (size_t)(end - line));
        size_t len = (size_t)((nl ? nl : end) - line);
        if (index == 0) {
            if (len < 2 || line[0] != 'M' || line[1] != 'E')
                return 0; /* not a scan: the echo of QT, ME... */
        } else if (index == 1) {
            if (len != 3 || !line_ok(line, len)) {
                ++*bad;
                return 0;
            }
            if (line[0] != '9' || line[1] != '9')
                return 0; /* the 00 acknowledgement */
        } else {
            if (!line_ok(line, len)) {
                ++*bad;
                return 0;
            }
            if (index >= 3) { /* line 2 is the timestamp */
                memcpy(data + got, line, len - 1);
                got += len - 1;
            }
        }
        ++index;
        line = nl ? nl + 1 : end;
    }
    if (got % 6 || got / 6 > MAX_STEPS) {
        ++*bad;
        return 0;
    }
    size_t count = got / 6;
    for (size_t i = 0; i < count; i++) {
        const unsigned char *v = data + 6 * i;
        ranges[i] = ((long)(v[0] - 0x30) << 12) | ((v[1] - 0x30) << 6) | (v[2] - 0x30);
        intens[i] = ((long)(v[3] - 0x30) << 12) | ((v[4] - 0x30) << 6) | (v[5] - 0x30);
    }
    double t = wall_s();
    fprintf(out, "%014.3f clogger 6665 ranger 00 001 001 %zu", t, count);
    for (size_t i = 0; i < count; i++)
        fprintf(out, " %.3f", ranges[i] / 1000.0);
    fprintf(out, "\n");
    fflush(out);
    fprintf(out, "%014.3f clogger 6665 ranger 00 001 003 %zu", t, count);
    for (size_t i = 0; i < count; i++)
        fprintf(out, " %.3f", (double)intens[i]);
    fprintf(out, "\n");
    fflush(out);
    return 1;
}

int main(int argc, char **argv)
{
    if (argc != 5) {
        fprintf(stderr, "usage: %s PORT OUTLOG LATENCYFILE DURATION\n", argv[0]);
        return 2;
    }
    int fd = open(argv[1], O_RDWR | O_NOCTTY);
    if (fd < 0) {
        perror(argv[1]);
        return 2;
    }
    struct termios tio;
    if (tcgetattr(fd, &tio) == 0) {
        cfmakeraw(&tio);
        cfsetispeed(&tio, B115200);
        cfsetospeed(&tio, B115200);
        tcsetattr(fd, TCSANOW, &tio);
    }
    FILE *out = fopen(argv[2], "w");
    if (!out) {
        perror(argv[2]);
        return 2;
    }
    double duration = atof(argv[4]);
    static unsigned char buf[BUF];
    static double arrival[MAX_SCANS], written[MAX_SCANS];
    size_t have = 0;
    int scans = 0, bad = 0;
    struct pollfd pfd = {fd, POLLIN, 0};

    send_command(fd, "QT\n");
    while (poll(&pfd, 1, 200) > 0 && read(fd, buf, BUF) > 0)
        ; /* drain until quiet */
    send_command(fd, "ME0000108000000\n");
    double stop_at = now_s() + duration;
    while (now_s() < stop_at) {
        int r = poll(&pfd, 1, 100);
        if (r < 0 && errno == EINTR)
            continue;
        if (r <= 0)
            continue;
        ssize_t n = read(fd, buf + have, BUF - have);
        if (n <= 0) {
            if (n < 0 && (errno == EAGAIN || errno == EINTR))
                continue;
            fprintf(stderr, "read: port gone\n");
            break;
        }
        double t = now_s();
        have += (size_t)n;
        size_t start = 0;
        for (;;) { /* every whole reply in the buffer */
            unsigned char *blank = memmem(buf + start, have - start, "\n\n", 2);
            if (!blank)
                break;
            size_t len = (size_t)(blank - (buf + start));
            if (log_reply(out, buf + start, len, &bad) && scans < MAX_SCANS) {
                arrival[scans] = t;
                written[scans] = now_s();
                scans++;
            }
            start += len + 2;
        }
        memmove(buf, buf + start, have - start);
        have -= start;
        if (have == BUF)
            have = 0; /* no reply is that long: noise */
    }
    send_command(fd, "QT\n");
    fclose(out);
    FILE *lat = fopen(argv[3], "w");
    if (lat) {
        for (int i = 0; i < scans; i++)
            fprintf(lat, "%.9f %.9f\n", arrival[i], written[i]);
        fclose(lat);
    }
    printf("scans %d bad %d\n", scans, bad);
    close(fd);
    return 0;
}
