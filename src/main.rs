fn main() {
    quiet_vulkan_loader();
    std::process::exit(vibromap::cli::main());
}

/// Mesa's Vulkan drivers print "error: XDG_RUNTIME_DIR is invalid or not set" on every adapter
/// probe when the variable is missing (batch jobs, containers, CI), which reads like a vibromap
/// failure. They only need some writable directory there; point it at the temp dir for this
/// process. Done first thing in `main`, before any thread exists, so setting it is sound.
fn quiet_vulkan_loader() {
    let usable = std::env::var_os("XDG_RUNTIME_DIR")
        .map(|d| std::path::Path::new(&d).is_dir())
        .unwrap_or(false);
    if !usable {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
}
