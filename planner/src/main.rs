//! `lbr-planner`: the planner daemon and its command-line tools.
fn main() {
    eprintln!("lbr-planner: not yet implemented");
    std::process::exit(2);
}
