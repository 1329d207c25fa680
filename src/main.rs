fn main() {
    std::process::exit(vibromap::cli::main());
}
