fn main() {
    println!("altifuse-bench: subcommands come with the accuracy benchmark");
}
