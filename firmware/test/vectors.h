/* Reader for firmware/vectors.txt, shared by the host unit tests and the fuzzer. */
#ifndef SMACTL_TEST_VECTORS_H
#define SMACTL_TEST_VECTORS_H

#include <stddef.h>
#include <stdint.h>

#define VEC_MAX 256
#define VEC_FIELD 128

typedef struct {
    int line;
    char kind[16];
    char name[64];
    uint8_t bytes[VEC_FIELD];
    size_t nbytes;
    char expect[256]; /* the fourth field, trimmed */
} vector_t;

/* Reads every vector of path into v (at most max).  Returns the count, or -1 with a message
 * on stderr if the file cannot be read or a line is malformed. */
int vectors_load(const char *path, vector_t *v, int max);

/* Parses hex (no separators) into out; returns the byte count or -1. */
int hex_decode(const char *hex, uint8_t *out, size_t cap);

#endif
