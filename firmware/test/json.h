/* A small JSON reader for the test-vector file: objects, arrays, strings (no
 * escapes beyond \" and \\), integers, true/false/null. Enough for
 * docs/protocol_vectors.json, which the Python codec's tests read too. */
#ifndef BP_TEST_JSON_H
#define BP_TEST_JSON_H

#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef enum { J_NULL, J_BOOL, J_NUM, J_STR, J_ARR, J_OBJ } jkind;

typedef struct jval {
    jkind kind;
    long long num;
    char *str;          /* J_STR */
    struct jval *items; /* J_ARR, J_OBJ: n values */
    char **keys;        /* J_OBJ */
    size_t n;
} jval;

static const char *j_at;

static void j_fail(const char *why)
{
    fprintf(stderr, "json: %s near \"%.20s\"\n", why, j_at);
    exit(2);
}

static void j_ws(void)
{
    while (isspace((unsigned char)*j_at))
        j_at++;
}

static char *j_string(void)
{
    if (*j_at != '"')
        j_fail("expected a string");
    size_t len = 0;
    for (const char *p = ++j_at; *p && *p != '"'; p += (*p == '\\' && p[1]) ? 2 : 1)
        len++;
    size_t n = 0;
    char *out = malloc(len + 1);
    while (*j_at != '"') {
        if (!*j_at)
            j_fail("unterminated string");
        if (*j_at == '\\')
            j_at++;
        out[n++] = *j_at++;
    }
    j_at++;
    out[n] = 0;
    return out;
}

static jval j_value(void);

static void j_push(jval *v, jval item, char *key)
{
    v->items = realloc(v->items, (v->n + 1) * sizeof *v->items);
    v->items[v->n] = item;
    if (v->kind == J_OBJ) {
        v->keys = realloc(v->keys, (v->n + 1) * sizeof *v->keys);
        v->keys[v->n] = key;
    }
    v->n++;
}

static jval j_value(void)
{
    jval v = {0};
    j_ws();
    char c = *j_at;
    if (c == '{' || c == '[') {
        v.kind = c == '{' ? J_OBJ : J_ARR;
        char close = c == '{' ? '}' : ']';
        j_at++;
        j_ws();
        if (*j_at == close) {
            j_at++;
            return v;
        }
        for (;;) {
            char *key = NULL;
            if (v.kind == J_OBJ) {
                j_ws();
                key = j_string();
                j_ws();
                if (*j_at++ != ':')
                    j_fail("expected ':'");
            }
            j_push(&v, j_value(), key);
            j_ws();
            if (*j_at == ',') {
                j_at++;
                continue;
            }
            if (*j_at++ != close)
                j_fail("expected ',' or a closing bracket");
            return v;
        }
    }
    if (c == '"') {
        v.kind = J_STR;
        v.str = j_string();
        return v;
    }
    if (c == '-' || isdigit((unsigned char)c)) {
        char *end;
        v.kind = J_NUM;
        v.num = strtoll(j_at, &end, 10);
        if (*end == '.' || *end == 'e' || *end == 'E')
            j_fail("only integers are expected");
        j_at = end;
        return v;
    }
    if (!strncmp(j_at, "true", 4) || !strncmp(j_at, "false", 5)) {
        v.kind = J_BOOL;
        v.num = *j_at == 't';
        j_at += v.num ? 4 : 5;
        return v;
    }
    if (!strncmp(j_at, "null", 4)) {
        j_at += 4;
        return v;
    }
    j_fail("unexpected character");
    return v;
}

static jval json_load(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        perror(path);
        exit(2);
    }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    rewind(f);
    char *text = malloc((size_t)n + 1);
    if (fread(text, 1, (size_t)n, f) != (size_t)n) {
        perror(path);
        exit(2);
    }
    text[n] = 0;
    fclose(f);
    j_at = text;
    return j_value();
}

/* The member `key` of an object, or NULL. */
static const jval *json_get(const jval *obj, const char *key)
{
    for (size_t i = 0; obj->kind == J_OBJ && i < obj->n; i++)
        if (!strcmp(obj->keys[i], key))
            return &obj->items[i];
    return NULL;
}

/* Hex string → bytes (out needs strlen/2); returns the byte count. */
static size_t hex_bytes(const char *hex, unsigned char *out)
{
    size_t n = strlen(hex) / 2;
    for (size_t i = 0; i < n; i++) {
        unsigned v;
        if (sscanf(hex + 2 * i, "%2x", &v) != 1)
            j_fail("bad hex");
        out[i] = (unsigned char)v;
    }
    return n;
}

#endif
