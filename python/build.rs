fn main() { smf_build::link_libtorch() }
