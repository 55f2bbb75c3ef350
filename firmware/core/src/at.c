#include "locar/at.h"

#include <ctype.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

void at_line_init(at_line_t *line) { memset(line, 0, sizeof *line); }

at_line_status_t at_line_feed(at_line_t *line, uint8_t byte)
{
    if (byte == '\r' || byte == '\n') {
        bool pair = (byte == '\n' && line->last_was_cr);
        line->last_was_cr = (byte == '\r');
        if (pair) return AT_LINE_PENDING;
        at_line_status_t status = AT_LINE_READY;
        if (line->overflow) status = AT_LINE_TOO_LONG;
        else if (line->bad_char) status = AT_LINE_BAD_CHAR;
        line->buf[line->len] = '\0';
        if (status != AT_LINE_READY) line->buf[0] = '\0';
        line->len = 0;
        line->overflow = false;
        line->bad_char = false;
        return status;
    }
    line->last_was_cr = false;
    if (byte == '\b' || byte == 0x7F) { /* terminal users fix typos */
        if (line->len > 0 && !line->overflow) line->len--;
        return AT_LINE_PENDING;
    }
    if (byte < 0x20 || byte > 0x7E) {
        if (byte != '\t') line->bad_char = true;
        else byte = ' ';
    }
    if (line->len >= AT_LINE_MAX - 1) {
        line->overflow = true;
        return AT_LINE_PENDING;
    }
    line->buf[line->len++] = (char)byte;
    return AT_LINE_PENDING;
}

static bool is_sep(char c) { return c == ' ' || c == ','; }

at_parse_status_t at_parse(const char *line, at_command_t *out)
{
    memset(out, 0, sizeof *out);
    while (*line == ' ') line++;
    if (*line == '\0') return AT_PARSE_EMPTY;
    if (toupper((unsigned char)line[0]) != 'A' || toupper((unsigned char)line[1]) != 'T') return AT_PARSE_NOT_AT;
    line += 2;
    if (*line == '\0' || *line == ' ') {
        while (*line == ' ') line++;
        return *line == '\0' ? AT_PARSE_OK : AT_PARSE_BAD_NAME;
    }
    if (*line != '+') return AT_PARSE_BAD_NAME;
    line++;
    size_t n = 0;
    while (*line && !is_sep(*line) && *line != '=' && *line != '?') {
        unsigned char c = (unsigned char)*line;
        if (!isalnum(c) || n + 1 >= AT_NAME_MAX) return AT_PARSE_BAD_NAME;
        out->name[n++] = (char)toupper(c);
        line++;
    }
    if (n == 0) return AT_PARSE_BAD_NAME;
    /* accept the common "AT+X=5" and "AT+X?" spellings too */
    if (*line == '?') {
        line++;
        while (*line == ' ') line++;
        return *line == '\0' ? AT_PARSE_OK : AT_PARSE_BAD_NAME;
    }
    if (*line == '=') {
        /* "AT+X=" says a value follows: with none, that is one empty argument (which no command takes),
         * not the read-back of a bare "AT+X" */
        line++;
        while (is_sep(*line)) line++;
        if (*line == '\0') {
            out->argc = 1;
            return AT_PARSE_OK;
        }
    }
    for (;;) {
        while (is_sep(*line)) line++;
        if (*line == '\0') break;
        if (out->argc >= AT_MAX_ARGS) return AT_PARSE_TOO_MANY_ARGS;
        size_t k = 0;
        char *dst = out->args[out->argc];
        while (*line && !is_sep(*line)) {
            if (k + 1 >= sizeof out->args[0]) return AT_PARSE_TOO_MANY_ARGS;
            dst[k++] = *line++;
        }
        dst[k] = '\0';
        out->argc++;
    }
    return AT_PARSE_OK;
}

bool at_parse_int(const char *text, long min, long max, long *out)
{
    /* A sign is taken only where the range holds negative values (AT+RSSI); elsewhere "-0" is a typo,
     * not a zero, and '+' is never the firmware's spelling. */
    bool negative = false;
    if (*text == '-' && min < 0) {
        negative = true;
        text++;
    }
    int base = 10;
    if (text[0] == '0' && (text[1] == 'x' || text[1] == 'X')) {
        base = 16;
        text += 2;
    }
    if (*text == '\0') return false;
    long long value = 0;
    for (; *text; text++) {
        int d;
        char c = *text;
        if (c >= '0' && c <= '9') d = c - '0';
        else if (base == 16 && c >= 'a' && c <= 'f') d = c - 'a' + 10;
        else if (base == 16 && c >= 'A' && c <= 'F') d = c - 'A' + 10;
        else return false;
        value = value * base + d;
        if (value > 0x7FFFFFFFLL) return false; /* checked per digit: value * 16 + 15 cannot overflow */
    }
    if (negative) {
        if (value == 0) return false; /* "-0", "-00", "-0x0" */
        value = -value;
    }
    if (value < min || value > max) return false;
    *out = (long)value;
    return true;
}

void textbuf_init(textbuf_t *tb, char *buf, size_t cap)
{
    tb->buf = buf;
    tb->cap = cap;
    tb->len = 0;
    tb->truncated = false;
    if (cap) buf[0] = '\0';
}

void textbuf_printf(textbuf_t *tb, const char *fmt, ...)
{
    if (tb->len + 1 >= tb->cap) {
        tb->truncated = true;
        return;
    }
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(tb->buf + tb->len, tb->cap - tb->len, fmt, ap);
    va_end(ap);
    if (n < 0) return;
    if ((size_t)n >= tb->cap - tb->len) {
        tb->len = tb->cap - 1;
        tb->truncated = true;
    } else {
        tb->len += (size_t)n;
    }
}
