//! The `moirl` command-line tool: [`moirl::cli::main`] (each subcommand lives in its own module
//! under `src/cli/`). A binary of one's own that links feature plugins calls the same function.

fn main() {
    moirl::cli::main()
}
