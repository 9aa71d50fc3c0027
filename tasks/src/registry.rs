//! The registry: every task by name. Each task folder supplies its own entry.

use crate::TaskError;
use crate::task::TaskEntry;

static REGISTRY: [TaskEntry; 4] = [
    crate::stack_cube::ENTRY,
    crate::pick_cube::ENTRY,
    crate::push_cube::ENTRY,
    crate::peg_insertion_side::ENTRY,
];

/// Every registered task.
pub fn registry() -> &'static [TaskEntry] {
    &REGISTRY
}

/// Looks a task up by name.
pub fn task_entry(name: &str) -> Result<&'static TaskEntry, TaskError> {
    registry()
        .iter()
        .find(|e| e.name == name)
        .ok_or_else(|| TaskError::UnknownTask {
            name: name.to_string(),
            known: registry()
                .iter()
                .map(|e| e.name)
                .collect::<Vec<_>>()
                .join(", "),
        })
}
