//! `lbr-controller`: RT set-up, FRI socket, IPC bridge, configuration.
fn main() {
    eprintln!("lbr-controller: not yet implemented");
    std::process::exit(2);
}
