/* The one decoder of resource locations (uri.h). */
#define _GNU_SOURCE
#include "uri.h"

#include <fcntl.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <unistd.h>

#include "files.h"

static int hex(int c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* Percent-decoded copy of text[0..n), or NULL if an escape is malformed. */
static char *percent_decoded(const char *text, size_t n) {
    char *out = malloc(n + 1), *o = out;
    size_t k;
    if (out == NULL) return NULL;
    for (k = 0; k < n; k++) {
        if (text[k] != '%') {
            *o++ = text[k];
        } else if (k + 2 < n && hex(text[k + 1]) >= 0 && hex(text[k + 2]) >= 0) {
            *o++ = (char)(hex(text[k + 1]) * 16 + hex(text[k + 2]));
            k += 2;
        } else {
            free(out);
            return NULL;
        }
    }
    *o = '\0';
    return out;
}

static int valid_utf8(const unsigned char *s) {
    while (*s) {
        int extra = *s < 0x80 ? 0 : (*s >> 5) == 6 ? 1 : (*s >> 4) == 14 ? 2
                                   : (*s >> 3) == 30 ? 3 : -1;
        if (extra < 0) return 0;
        for (s++; extra > 0; extra--, s++)
            if ((*s >> 6) != 2) return 0;
    }
    return 1;
}

/* The folder (malloc'd, taken), if its name is UTF-8 text; else NULL with the reason. */
static char *utf8_folder(char *folder, char *why, size_t size) {
    if (valid_utf8((const unsigned char *)folder)) return folder;
    snprintf(why, size, "the resource folder \"%s\" is not UTF-8 text, which Python needs",
             folder);
    free(folder);
    return NULL;
}

static void trim_slashes(char *path) {
    size_t n = strlen(path);
    while (n > 1 && path[n - 1] == '/') path[--n] = '\0';
}

/* The local folder a file: URI names, or NULL with the reason in `why`. */
char *cosim_resource_folder(const char *uri, char *why, size_t size) {
    const char *rest, *path;
    size_t n;
    char *decoded, *raw;
    if (uri == NULL || *uri == '\0') {
        snprintf(why, size, "no fmuResourceLocation was given");
        return NULL;
    }
    if (strncasecmp(uri, "file:", 5) != 0) {
        snprintf(why, size, "fmuResourceLocation \"%s\" is not a file: URI", uri);
        return NULL;
    }
    rest = uri + 5;
    if (strncmp(rest, "//", 2) == 0) { /* an authority: empty or localhost */
        const char *slash = strchr(rest + 2, '/');
        size_t authority = slash ? (size_t)(slash - rest - 2) : strlen(rest + 2);
        if (slash == NULL ||
            (authority != 0 && !(authority == 9 && strncasecmp(rest + 2, "localhost", 9) == 0))) {
            snprintf(why, size, "fmuResourceLocation \"%s\" names another host or no path", uri);
            return NULL;
        }
        path = slash;
    } else {
        path = rest;
    }
    if (*path != '/') {
        snprintf(why, size, "fmuResourceLocation \"%s\" has no absolute path", uri);
        return NULL;
    }
    n = strcspn(path, "?#"); /* RFC 3986: the path ends at a query or a fragment */
    decoded = percent_decoded(path, n);
    if (decoded != NULL) {
        trim_slashes(decoded);
        if (cosim_is_folder(decoded)) goto found;
    }
    raw = strdup(path); /* a host that did not escape its path ('#', '%', ' ' as they are) */
    if (raw != NULL) {
        trim_slashes(raw);
        if (cosim_is_folder(raw)) {
            free(decoded);
            decoded = raw;
            goto found;
        }
        free(raw);
    }
    snprintf(why, size, "fmuResourceLocation \"%s\" names no folder (decoded: \"%s\")", uri,
             decoded ? decoded : "malformed percent-escape");
    free(decoded);
    return NULL;
found:
    return utf8_folder(decoded, why, size);
}

/* FMI 3's resourcePath: the folder's absolute native path (with a trailing '/'), no URI. */
char *cosim_resource_path(const char *path, char *why, size_t size) {
    char *folder;
    if (path == NULL || *path == '\0') {
        snprintf(why, size, "no resourcePath was given (the FMU runs from its resources)");
        return NULL;
    }
    if (*path != '/') {
        snprintf(why, size, "resourcePath \"%s\" is not an absolute path", path);
        return NULL;
    }
    if ((folder = strdup(path)) == NULL) {
        snprintf(why, size, "out of memory");
        return NULL;
    }
    trim_slashes(folder);
    if (!cosim_is_folder(folder)) {
        snprintf(why, size, "resourcePath \"%s\" names no folder", path);
        free(folder);
        return NULL;
    }
    return utf8_folder(folder, why, size);
}

/* The path to give pythonfmu, which turns every "%20" into a space: the folder itself, or
 * for a path holding "%20", the same folder through a handle on its parent. */
char *cosim_path_for_pythonfmu(const char *folder, int *handle) {
    const char *slash = strrchr(folder, '/');
    char parent[PATH_MAX], *path;
    size_t n;
    *handle = -1;
    if (strstr(folder, "%20") == NULL) return strdup(folder);
    if (slash == NULL || strstr(slash, "%20") != NULL) return NULL;
    n = (size_t)(slash - folder);
    if (n == 0 || n >= sizeof parent) return NULL;
    memcpy(parent, folder, n);
    parent[n] = '\0';
    *handle = open(parent, O_PATH | O_DIRECTORY | O_CLOEXEC);
    if (*handle < 0) return NULL;
    if ((path = malloc(64 + strlen(slash))) != NULL)
        sprintf(path, "/proc/self/fd/%d%s", *handle, slash);
    return path;
}

