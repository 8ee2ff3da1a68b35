"""FMI side of the FMUs: the slave base class and the build script."""
