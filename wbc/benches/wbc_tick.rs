//! One control tick of the whole-body controllers on the wqm with four wheel contacts.
fn main() {}
