/* Reader for firmware/vectors.txt (format in PROTOCOL.md). */
#include "vectors.h"

#include <ctype.h>
#include <stdio.h>
#include <string.h>

static char *trim(char *s)
{
    while (isspace((unsigned char)*s)) {
        s++;
    }
    size_t n = strlen(s);
    while (n > 0 && isspace((unsigned char)s[n - 1])) {
        s[--n] = '\0';
    }
    return s;
}

static int hexval(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    c = (char)tolower((unsigned char)c);
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

int hex_decode(const char *hex, uint8_t *out, size_t cap)
{
    size_t n = strlen(hex);
    if (n % 2 != 0 || n / 2 > cap) {
        return -1;
    }
    for (size_t i = 0; i < n / 2; i++) {
        int hi = hexval(hex[2 * i]);
        int lo = hexval(hex[2 * i + 1]);
        if (hi < 0 || lo < 0) {
            return -1;
        }
        out[i] = (uint8_t)(hi * 16 + lo);
    }
    return (int)(n / 2);
}

static int copy_field(char *dst, size_t cap, const char *src)
{
    if (strlen(src) >= cap) {
        return -1;
    }
    strcpy(dst, src);
    return 0;
}

int vectors_load(const char *path, vector_t *v, int max)
{
    FILE *fp = fopen(path, "r");
    if (fp == NULL) {
        fprintf(stderr, "%s: cannot open\n", path);
        return -1;
    }
    char line[1024];
    int count = 0;
    int lineno = 0;
    while (fgets(line, sizeof line, fp) != NULL) {
        lineno++;
        char *hash = strchr(line, '#');
        if (hash != NULL) {
            *hash = '\0';
        }
        char *s = trim(line);
        if (*s == '\0') {
            continue;
        }
        char *field[4];
        int nf = 0;
        char *rest = s;
        while (nf < 4) {
            char *bar = (nf < 3) ? strchr(rest, '|') : NULL;
            if (bar != NULL) {
                *bar = '\0';
            }
            field[nf++] = trim(rest);
            if (bar == NULL) {
                break;
            }
            rest = bar + 1;
        }
        if (nf != 4 || count >= max) {
            fprintf(stderr, "%s:%d: expected 'kind | name | hex | expectation'\n", path, lineno);
            fclose(fp);
            return -1;
        }
        vector_t *x = &v[count];
        memset(x, 0, sizeof *x);
        x->line = lineno;
        int h = hex_decode(field[2], x->bytes, sizeof x->bytes);
        if (copy_field(x->kind, sizeof x->kind, field[0]) || copy_field(x->name, sizeof x->name, field[1]) ||
            copy_field(x->expect, sizeof x->expect, field[3]) || h < 0) {
            fprintf(stderr, "%s:%d: bad field (hex or too long)\n", path, lineno);
            fclose(fp);
            return -1;
        }
        x->nbytes = (size_t)h;
        count++;
    }
    fclose(fp);
    return count;
}
