//! The `snowpen` command-line interface (work in progress).
fn main() {
    eprintln!("snowpen: under construction");
    std::process::exit(2);
}
