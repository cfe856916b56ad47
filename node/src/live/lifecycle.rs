//! The managed-node state machine of ROS 2 (design article "Managed nodes", as
//! rcl_lifecycle implements it): the four primary states, the transitions available from
//! each, and what a `~/change_state` request leads to. The services and the work of each
//! transition are in [`super::managed`].

use scenefilter_msgs::lifecycle_msgs::{State, Transition, TransitionDescription};

/// A primary state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Primary {
    Unconfigured,
    Inactive,
    Active,
    Finalized,
}

impl Primary {
    pub fn state(self) -> State {
        match self {
            Primary::Unconfigured => State::new(State::PRIMARY_STATE_UNCONFIGURED, "unconfigured"),
            Primary::Inactive => State::new(State::PRIMARY_STATE_INACTIVE, "inactive"),
            Primary::Active => State::new(State::PRIMARY_STATE_ACTIVE, "active"),
            Primary::Finalized => State::new(State::PRIMARY_STATE_FINALIZED, "finalized"),
        }
    }

    /// Every state a managed node can be in, primary and transition states, as
    /// `~/get_available_states` lists them.
    pub fn all_states() -> Vec<State> {
        let mut states = vec![State::new(State::PRIMARY_STATE_UNKNOWN, "unknown")];
        states.extend(
            [
                Primary::Unconfigured,
                Primary::Inactive,
                Primary::Active,
                Primary::Finalized,
            ]
            .map(Primary::state),
        );
        states.extend(
            [
                Work::Configure,
                Work::Cleanup,
                Work::Shutdown,
                Work::Activate,
            ]
            .map(|w| w.transition_state()),
        );
        states.push(State::new(
            State::TRANSITION_STATE_DEACTIVATING,
            "deactivating",
        ));
        states.push(State::new(
            State::TRANSITION_STATE_ERRORPROCESSING,
            "errorprocessing",
        ));
        states
    }
}

/// What a transition does to the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Work {
    /// Load the weights, subscribe, create the publishers.
    Configure,
    /// Drop what configure made.
    Cleanup,
    /// Start publishing.
    Activate,
    /// Stop publishing; keep the network's state.
    Deactivate,
    /// Drop everything; the node is finalized.
    Shutdown,
}

impl Work {
    /// The transition state the node is in while the work runs.
    fn transition_state(self) -> State {
        match self {
            Work::Configure => State::new(State::TRANSITION_STATE_CONFIGURING, "configuring"),
            Work::Cleanup => State::new(State::TRANSITION_STATE_CLEANINGUP, "cleaningup"),
            Work::Activate => State::new(State::TRANSITION_STATE_ACTIVATING, "activating"),
            Work::Deactivate => State::new(State::TRANSITION_STATE_DEACTIVATING, "deactivating"),
            Work::Shutdown => State::new(State::TRANSITION_STATE_SHUTTINGDOWN, "shuttingdown"),
        }
    }

    /// The transition that ends the work when it succeeded, and the state it reaches.
    fn on_success(self) -> (Transition, Primary) {
        let t = |id, label| Transition::new(id, label);
        match self {
            Work::Configure => (
                t(
                    Transition::TRANSITION_ON_CONFIGURE_SUCCESS,
                    "transition_success",
                ),
                Primary::Inactive,
            ),
            Work::Cleanup => (
                t(
                    Transition::TRANSITION_ON_CLEANUP_SUCCESS,
                    "transition_success",
                ),
                Primary::Unconfigured,
            ),
            Work::Activate => (
                t(
                    Transition::TRANSITION_ON_ACTIVATE_SUCCESS,
                    "transition_success",
                ),
                Primary::Active,
            ),
            Work::Deactivate => (
                t(
                    Transition::TRANSITION_ON_DEACTIVATE_SUCCESS,
                    "transition_success",
                ),
                Primary::Inactive,
            ),
            Work::Shutdown => (
                t(
                    Transition::TRANSITION_ON_SHUTDOWN_SUCCESS,
                    "transition_success",
                ),
                Primary::Finalized,
            ),
        }
    }
}

/// The transitions out of `from`: (transition, the work it runs).
fn transitions(from: Primary) -> Vec<(Transition, Work)> {
    let t = |id, label| Transition::new(id, label);
    match from {
        Primary::Unconfigured => vec![
            (
                t(Transition::TRANSITION_CONFIGURE, "configure"),
                Work::Configure,
            ),
            (
                t(Transition::TRANSITION_UNCONFIGURED_SHUTDOWN, "shutdown"),
                Work::Shutdown,
            ),
        ],
        Primary::Inactive => vec![
            (t(Transition::TRANSITION_CLEANUP, "cleanup"), Work::Cleanup),
            (
                t(Transition::TRANSITION_ACTIVATE, "activate"),
                Work::Activate,
            ),
            (
                t(Transition::TRANSITION_INACTIVE_SHUTDOWN, "shutdown"),
                Work::Shutdown,
            ),
        ],
        Primary::Active => vec![
            (
                t(Transition::TRANSITION_DEACTIVATE, "deactivate"),
                Work::Deactivate,
            ),
            (
                t(Transition::TRANSITION_ACTIVE_SHUTDOWN, "shutdown"),
                Work::Shutdown,
            ),
        ],
        Primary::Finalized => vec![],
    }
}

/// `~/get_available_transitions`: each transition out of `from`, from it to the
/// transition state it enters (as rcl_lifecycle describes them).
pub fn available_transitions(from: Primary) -> Vec<TransitionDescription> {
    transitions(from)
        .into_iter()
        .map(|(transition, work)| TransitionDescription {
            transition,
            start_state: from.state(),
            goal_state: work.transition_state(),
        })
        .collect()
}

/// `~/get_transition_graph`: every transition of the machine, the ends of the work
/// included.
pub fn transition_graph() -> Vec<TransitionDescription> {
    let mut graph = Vec::new();
    for from in [Primary::Unconfigured, Primary::Inactive, Primary::Active] {
        for (transition, work) in transitions(from) {
            let (done, to) = work.on_success();
            graph.push(TransitionDescription {
                transition,
                start_state: from.state(),
                goal_state: work.transition_state(),
            });
            graph.push(TransitionDescription {
                transition: done,
                start_state: work.transition_state(),
                goal_state: to.state(),
            });
        }
    }
    graph
}

/// An accepted `~/change_state` request: the two steps it takes (into the transition
/// state, then out of it on success) and the work between them.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub work: Work,
    pub transition: Transition,
    pub from: Primary,
    pub via: State,
    pub done: Transition,
    pub to: Primary,
}

/// The step `request` asks for from `from`: by id, or by label when the id is 0
/// (`ros2 lifecycle set NODE configure` sends the id it looked up; other clients may send
/// only the label). `None` when no such transition leaves `from`.
pub fn step(from: Primary, request: &Transition) -> Option<Step> {
    transitions(from)
        .into_iter()
        .find(|(t, _)| {
            if request.id == Transition::TRANSITION_CREATE && !request.label.is_empty() {
                t.label == request.label
            } else {
                t.id == request.id
            }
        })
        .map(|(transition, work)| {
            let (done, to) = work.on_success();
            Step {
                work,
                transition,
                from,
                via: work.transition_state(),
                done,
                to,
            }
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn by_id(id: u8) -> Transition {
        Transition::new(id, "")
    }

    #[test]
    fn the_walk_of_the_design_article() {
        let s = step(
            Primary::Unconfigured,
            &by_id(Transition::TRANSITION_CONFIGURE),
        )
        .unwrap();
        assert_eq!((s.work, s.to), (Work::Configure, Primary::Inactive));
        assert_eq!(s.via.id, State::TRANSITION_STATE_CONFIGURING);
        let s = step(Primary::Inactive, &by_id(Transition::TRANSITION_ACTIVATE)).unwrap();
        assert_eq!(s.to, Primary::Active);
        let s = step(Primary::Active, &by_id(Transition::TRANSITION_DEACTIVATE)).unwrap();
        assert_eq!(s.to, Primary::Inactive);
        let s = step(Primary::Inactive, &by_id(Transition::TRANSITION_CLEANUP)).unwrap();
        assert_eq!(s.to, Primary::Unconfigured);
        let s = step(Primary::Active, &Transition::new(0, "shutdown")).unwrap();
        assert_eq!(s.transition.id, Transition::TRANSITION_ACTIVE_SHUTDOWN);
        assert_eq!(s.to, Primary::Finalized);
    }

    #[test]
    fn transitions_that_do_not_leave_the_state_are_refused() {
        assert!(step(
            Primary::Unconfigured,
            &by_id(Transition::TRANSITION_ACTIVATE)
        )
        .is_none());
        assert!(step(Primary::Active, &by_id(Transition::TRANSITION_CONFIGURE)).is_none());
        assert!(step(
            Primary::Inactive,
            &by_id(Transition::TRANSITION_ACTIVE_SHUTDOWN)
        )
        .is_none());
        assert!(step(Primary::Finalized, &Transition::new(0, "configure")).is_none());
        assert!(available_transitions(Primary::Finalized).is_empty());
        let labels: Vec<String> = available_transitions(Primary::Inactive)
            .into_iter()
            .map(|d| d.transition.label)
            .collect();
        assert_eq!(labels, ["cleanup", "activate", "shutdown"]);
        assert_eq!(Primary::all_states().len(), 11);
        assert_eq!(transition_graph().len(), 14);
    }
}
