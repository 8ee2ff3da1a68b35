/* Reading an FMU's own files: paths, whole files, the key=value records the build writes
 * (resources/cosim_python.txt). Shared by the entry library and the bridge. */
#ifndef COSIM_FILES_H
#define COSIM_FILES_H

char *cosim_joined(const char *a, const char *b);       /* a "/" b, malloc'd */
char *cosim_read_all(int fd);                           /* to the end, malloc'd, or NULL */
char *cosim_read_file(const char *folder, const char *name);
char *cosim_record_value(const char *record, const char *key);  /* malloc'd, or NULL */
int cosim_is_folder(const char *path);

#endif
