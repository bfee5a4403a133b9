//! Rerun timeline export of cbl flights (issue 11): being built.
