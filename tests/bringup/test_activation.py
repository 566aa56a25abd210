"""The demo's lifecycle manager when a node's answer is lost: it asks the node's state and goes on.

Under load a node's answer to change_state can be lost (rmw: "failed to send response (timeout)"):
a `realistic` graph run once stood for its whole time limit waiting for the planner's.
"""
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.task import Future

from nmpcb_bringup import demo


class _Client:
    def __init__(self, log, name):
        self.log, self.name = log, name

    def service_is_ready(self):
        return True

    def call_async(self, request):
        future = Future()
        self.log.append((self.name, request, future))
        return future

    def remove_pending_request(self, future):
        future.cancel()


class _Monitor:
    def __init__(self):
        self.calls = []
        self.node = self

    def create_client(self, srv_type, name):
        return _Client(self.calls, name)

    def settled(self, nodes, seconds):
        return True


def _answer_state(future, state_id):
    response = GetState.Response()
    response.current_state.id = state_id
    future.set_result(response)


def _answer_change(future, success=True):
    response = ChangeState.Response()
    response.success = success
    future.set_result(response)


def _activation(monkeypatch):
    monkeypatch.setattr(demo, 'ANSWER_TIMEOUT_S', 0.0)      # every unanswered call is late at once
    monitor = _Monitor()
    return demo.Activation(monitor, ['planner'], ['planner']), monitor.calls


def test_a_lost_answer_to_configure_is_followed_by_get_state_and_the_node_already_there_is_activated(monkeypatch):
    activation, calls = _activation(monkeypatch)
    activation.poll()
    assert calls[-1][0] == 'planner/change_state' and calls[-1][1].transition.id == Transition.TRANSITION_CONFIGURE
    activation.poll()                                 # no answer: asked after
    name, request, future = calls[-1]
    assert name == 'planner/get_state' and calls[0][2].cancelled()
    _answer_state(future, State.PRIMARY_STATE_INACTIVE)
    activation.poll()
    assert calls[-1][0] == 'planner/change_state' and calls[-1][1].transition.id == Transition.TRANSITION_ACTIVATE
    _answer_change(calls[-1][2])
    activation.poll()
    assert 'planner' in activation.active_after_s and not activation.failed and not activation.transitions


def test_a_call_that_never_reached_the_node_is_sent_again(monkeypatch):
    activation, calls = _activation(monkeypatch)
    activation.poll()
    activation.poll()
    _answer_state(calls[-1][2], State.PRIMARY_STATE_UNCONFIGURED)
    activation.poll()
    assert [c[0] for c in calls] == ['planner/change_state', 'planner/get_state', 'planner/change_state']
    assert calls[-1][1].transition.id == Transition.TRANSITION_CONFIGURE


def test_a_node_that_never_answers_fails_the_activation_and_the_car_stays_stopped(monkeypatch, capsys):
    activation, calls = _activation(monkeypatch)
    for _ in range(demo.MAX_UNANSWERED + 3):
        activation.poll()
    assert len(calls) == demo.MAX_UNANSWERED
    assert activation.failed.startswith('planner did not answer') and not activation.active_after_s
    assert 'the car stays stopped' in capsys.readouterr().err


def test_a_refusal_still_fails_at_once(monkeypatch):
    activation, calls = _activation(monkeypatch)
    activation.poll()
    _answer_change(calls[-1][2], success=False)
    activation.poll()
    assert activation.failed == 'planner refused to configure (its log says why); the car stays stopped'
