fn main() {
    // Test binaries must load the libpython they were built against.
    pyo3_build_config::add_libpython_rpath_link_args();
}
