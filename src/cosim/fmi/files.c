/* Reading an FMU's own files (files.h). */
#define _GNU_SOURCE
#include "files.h"

#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

char *cosim_joined(const char *a, const char *b) {
    size_t n = strlen(a) + strlen(b) + 2;
    char *path = malloc(n);
    if (path != NULL) snprintf(path, n, "%s/%s", a, b);
    return path;
}

char *cosim_read_all(int fd) {
    size_t size = 0, capacity = 4096;
    ssize_t got;
    char *text = malloc(capacity), *grown;
    if (text == NULL) return NULL;
    while ((got = read(fd, text + size, capacity - size - 1)) > 0) {
        size += (size_t)got;
        if (capacity - size < 2) {
            if ((grown = realloc(text, capacity * 2)) == NULL) break;
            text = grown;
            capacity *= 2;
        }
    }
    text[size] = '\0';
    return text;
}

char *cosim_read_file(const char *folder, const char *name) {
    char *path = cosim_joined(folder, name), *text = NULL;
    int fd = path ? open(path, O_RDONLY | O_CLOEXEC) : -1;
    if (fd >= 0) {
        text = cosim_read_all(fd);
        close(fd);
    }
    free(path);
    return text;
}

/* The value of the first `key=value` line of a record, or NULL. */
char *cosim_record_value(const char *record, const char *key) {
    size_t n = strlen(key);
    const char *line = record;
    while (line != NULL && *line) {
        const char *end = strchr(line, '\n');
        size_t length = end ? (size_t)(end - line) : strlen(line);
        if (length > n && strncmp(line, key, n) == 0 && line[n] == '=') {
            char *value = malloc(length - n);
            if (value == NULL) return NULL;
            memcpy(value, line + n + 1, length - n - 1);
            value[length - n - 1] = '\0';
            return value;
        }
        line = end ? end + 1 : NULL;
    }
    return NULL;
}

int cosim_is_folder(const char *path) {
    struct stat info;
    return stat(path, &info) == 0 && S_ISDIR(info.st_mode);
}

/* ---- the resource location ----------------------------------------------------------- */

