/* The one decoder of resource locations, for every standard the FMUs speak. */
#ifndef COSIM_URI_H
#define COSIM_URI_H

#include <stddef.h>

/* The folder a resource location names, decoded as RFC 3986 and RFC 8089 say (the file:
 * scheme, an empty or "localhost" authority, percent-escapes to bytes, UTF-8); a host that
 * did not escape its path is understood too. NULL, with the reason in `why`, for anything
 * else: another host, a relative path, a bad escape, a folder that is not there. */
char *cosim_resource_folder(const char *uri, char *why, size_t size);

/* FMI 3's resourcePath (a native absolute path to a folder): the folder, or NULL with the
 * reason in `why` (not absolute, no folder there, not UTF-8). */
char *cosim_resource_path(const char *path, char *why, size_t size);

/* The path to give pythonfmu's binary, which turns every "%20" into a space: the folder,
 * or the same folder through /proc/self/fd/N (*handle: N, to close with the instance). */
char *cosim_path_for_pythonfmu(const char *folder, int *handle);

#endif
