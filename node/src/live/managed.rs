//! The lifecycle services of a managed node (`-p managed:=true`), as rclcpp_lifecycle
//! offers them: `~/change_state`, `~/get_state`, `~/get_available_states`,
//! `~/get_available_transitions`, `~/get_transition_graph`, and `~/transition_event`
//! published at each change of state. The state machine is [`super::lifecycle`]; the
//! work of each transition is the caller's ([`super::run`]).

use ros2_client::{
    Message, MessageTypeName, Name, Node, Publisher, RmwRequestId, Server, ServiceMapping,
    ServiceTypeName,
};
use scenefilter_msgs::lifecycle_msgs::srv::{
    ChangeStateRequest, ChangeStateResponse, EmptyRequest, GetAvailableStatesResponse,
    GetAvailableTransitionsResponse, GetStateResponse,
};
use scenefilter_msgs::lifecycle_msgs::{State, Transition, TransitionEvent};
use serde::{de::DeserializeOwned, Deserialize, Serialize};

use super::lifecycle::{self, Primary, Step, Work};
use crate::params::CommandLine;
use crate::qos;

/// A msgs type as ros2-client's services carry it (its `Message` marker trait is foreign
/// to both crates).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(transparent)]
pub(super) struct Wire<T>(pub T);

impl<T: Serialize + DeserializeOwned> Message for Wire<T> {}

type Service<Req, Resp> = Server<Wire<Req>, Wire<Resp>>;

/// A request to one of the lifecycle services.
pub(super) enum Request {
    ChangeState(RmwRequestId, Transition),
    GetState(RmwRequestId),
    GetAvailableStates(RmwRequestId),
    GetAvailableTransitions(RmwRequestId),
    GetTransitionGraph(RmwRequestId),
}

/// The lifecycle services, the transition events and the current state.
pub(super) struct LifecycleServices {
    change_state: Service<ChangeStateRequest, ChangeStateResponse>,
    get_state: Service<EmptyRequest, GetStateResponse>,
    get_available_states: Service<EmptyRequest, GetAvailableStatesResponse>,
    get_available_transitions: Service<EmptyRequest, GetAvailableTransitionsResponse>,
    get_transition_graph: Service<EmptyRequest, GetAvailableTransitionsResponse>,
    events: Publisher<TransitionEvent>,
    pub(super) state: Primary,
}

fn server<Req, Resp>(
    node: &mut Node,
    fqn: &str,
    name: &str,
    type_name: &str,
) -> anyhow::Result<Service<Req, Resp>>
where
    Wire<Req>: Message + Clone + 'static,
    Wire<Resp>: Message + 'static,
{
    let service_name =
        Name::new(fqn, name).map_err(|e| anyhow::anyhow!("service {fqn}/{name}: {e:?}"))?;
    node.create_server(
        ServiceMapping::Enhanced,
        &service_name,
        &ServiceTypeName::new("lifecycle_msgs", type_name),
        qos::reliable(10),
        qos::reliable(10),
    )
    .map_err(|e| anyhow::anyhow!("service {fqn}/{name}: {e:?}"))
}

impl LifecycleServices {
    /// Creates the services and `~/transition_event`; the node starts unconfigured.
    pub(super) fn create(node: &mut Node, cl: &CommandLine) -> anyhow::Result<Self> {
        let fqn = cl.fully_qualified_name();
        let event_topic = Name::new(&fqn, "transition_event")
            .map_err(|e| anyhow::anyhow!("{fqn}/transition_event: {e:?}"))?;
        let topic = node
            .create_topic(
                &event_topic,
                MessageTypeName::new("lifecycle_msgs", "TransitionEvent"),
                &qos::reliable(10),
            )
            .map_err(|e| anyhow::anyhow!("{fqn}/transition_event: {e:?}"))?;
        let events = node
            .create_publisher(&topic, None)
            .map_err(|e| anyhow::anyhow!("{fqn}/transition_event: {e:?}"))?;
        Ok(LifecycleServices {
            change_state: server(node, &fqn, "change_state", "ChangeState")?,
            get_state: server(node, &fqn, "get_state", "GetState")?,
            get_available_states: server(node, &fqn, "get_available_states", "GetAvailableStates")?,
            get_available_transitions: server(
                node,
                &fqn,
                "get_available_transitions",
                "GetAvailableTransitions",
            )?,
            get_transition_graph: server(
                node,
                &fqn,
                "get_transition_graph",
                "GetAvailableTransitions",
            )?,
            events,
            state: Primary::Unconfigured,
        })
    }

    /// The next request to any of the services (one that does not deserialise is logged
    /// and skipped).
    pub(super) async fn next(&self) -> Request {
        loop {
            let request = tokio::select! {
                r = self.change_state.async_receive_request() =>
                    r.map(|(id, Wire(req))| Request::ChangeState(id, req.transition)),
                r = self.get_state.async_receive_request() =>
                    r.map(|(id, _)| Request::GetState(id)),
                r = self.get_available_states.async_receive_request() =>
                    r.map(|(id, _)| Request::GetAvailableStates(id)),
                r = self.get_available_transitions.async_receive_request() =>
                    r.map(|(id, _)| Request::GetAvailableTransitions(id)),
                r = self.get_transition_graph.async_receive_request() =>
                    r.map(|(id, _)| Request::GetTransitionGraph(id)),
            };
            match request {
                Ok(r) => return r,
                Err(e) => tracing::warn!("lifecycle service request: {e:?}"),
            }
        }
    }

    /// Answers a request that only reads the state; returns a `~/change_state` request
    /// for the caller to carry out with [`LifecycleServices::change_state`].
    pub(super) async fn answer(&self, request: Request) -> Option<(RmwRequestId, Transition)> {
        let sent = match request {
            Request::ChangeState(id, t) => return Some((id, t)),
            Request::GetState(id) => {
                let current_state = self.state.state();
                let resp = GetStateResponse { current_state };
                self.get_state.async_send_response(id, Wire(resp)).await
            }
            Request::GetAvailableStates(id) => {
                let available_states = Primary::all_states();
                let resp = GetAvailableStatesResponse { available_states };
                self.get_available_states
                    .async_send_response(id, Wire(resp))
                    .await
            }
            Request::GetAvailableTransitions(id) => {
                let available_transitions = lifecycle::available_transitions(self.state);
                let resp = GetAvailableTransitionsResponse {
                    available_transitions,
                };
                self.get_available_transitions
                    .async_send_response(id, Wire(resp))
                    .await
            }
            Request::GetTransitionGraph(id) => {
                let available_transitions = lifecycle::transition_graph();
                let resp = GetAvailableTransitionsResponse {
                    available_transitions,
                };
                self.get_transition_graph
                    .async_send_response(id, Wire(resp))
                    .await
            }
        };
        if let Err(e) = sent {
            tracing::warn!("lifecycle service response: {e:?}");
        }
        None
    }

    /// Carries out a `~/change_state` request: publishes the step into the transition
    /// state, runs `work` (false: it failed, and the node goes back to where it was),
    /// publishes the step out and answers.
    pub(super) async fn change_state(
        &mut self,
        id: RmwRequestId,
        request: &Transition,
        work: impl FnOnce(Work) -> bool,
    ) {
        let success = match lifecycle::step(self.state, request) {
            None => {
                tracing::warn!(
                    "lifecycle: no transition `{}` ({}) from {}",
                    request.label,
                    request.id,
                    self.state.state().label
                );
                false
            }
            Some(step) => self.take(step, work),
        };
        let resp = ChangeStateResponse { success };
        if let Err(e) = self.change_state.async_send_response(id, Wire(resp)).await {
            tracing::warn!("lifecycle change_state response: {e:?}");
        }
    }

    fn take(&mut self, step: Step, work: impl FnOnce(Work) -> bool) -> bool {
        self.publish(step.transition.clone(), step.from.state(), step.via.clone());
        let ok = work(step.work);
        let (done, to) = if ok {
            (step.done, step.to)
        } else {
            let failure = Transition::new(step.done.id + 1, "transition_failure");
            (failure, step.from)
        };
        self.publish(done, step.via, to.state());
        tracing::info!(
            "lifecycle: {} -> {} ({})",
            step.from.state().label,
            to.state().label,
            step.transition.label
        );
        self.state = to;
        ok
    }

    fn publish(&self, transition: Transition, start_state: State, goal_state: State) {
        let timestamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or_default();
        let event = TransitionEvent {
            timestamp,
            transition,
            start_state,
            goal_state,
        };
        if let Err(e) = self.events.publish(event) {
            tracing::warn!("~/transition_event: {e:?}");
        }
    }
}
