"""``/detector``: the detector stage (:class:`hydro_ftc.core.engine.DetectorStage`: V3 (39),
Vr (42), I_m (45), r (46), isolation, "no decision") as a loop node
(:class:`~hydro_ftc.ros.loop_node.LoopNode`).

From ``/hydro/state`` only: ``/hydro/detector_status`` per sample (first: the controller waits
for it), ``/hydro/residual``; latched, at the first sample and on every change,
``/hydro/fault_flag`` (I_m) and ``/hydro/fault_class`` (JSON: class, time, confidence,
evidence). ``/diagnostics`` every 1/``diagnostics_rate_hz`` *simulated* seconds (counted in
samples, so lockstep stays deterministic): ``hydro_ftc/detector`` (OK, WARN above
``detector.warn_ratio``, ERROR while I_m = 1) and ``hydro_ftc/isolation``. A state must carry
the run's token, be valid, the first copy of its sample and inside this node's window.
Services: ``~/clear`` acknowledges (I_m := 0, nothing else), ``~/repair`` (I_m := 0, the bound
(42) restarted with the gap's hold-off). ``detector.persistence_s``, ``latch``,
``warn_ratio``, ``gap_holdoff_s`` are live.
"""
from __future__ import annotations

import json

from std_msgs.msg import Bool, Float64, String
from std_srvs.srv import Trigger

from ..bag.cdr import encode_float64
from ..core import isolation, topics
from ..core.engine import DetectorStage
from . import qos
from .diagnostics import Status, Updater
from .host import run_node
from .loop_node import LoopNode


class DetectorNode(LoopNode):
    """The detector: state k in, detector status k out (:class:`LoopNode`)."""

    NAME = 'detector'
    EXPECTED_PUBLISHERS = {topics.STATE: {'plant'}}

    def configure(self, values: dict) -> None:
        """The stage; the status (lockstep: its log first), flag, residual and class outputs
        (the class is latched: a late subscriber still gets it, so it is not awaited), the
        codecs, /diagnostics, ~/clear and ~/repair."""
        self.warn_ratio = values['detector.warn_ratio']
        self.diag_every = max(1, round(1.0 / (values['diagnostics_rate_hz'] * self.T)))
        self.stage = DetectorStage(self.scenario)
        self.pub_det = self.output(topics.DETECTOR_STATUS, peers=['controller'],
                                   record=topics.DETECTOR_STATUS_RECORD)
        self.pub_flag = self.output(topics.FAULT_FLAG, Bool, qos.LATCHED)
        self.pub_res = self.output(topics.RESIDUAL, Float64, logged=True)  # r: a status field
        self.pub_class = self.output(topics.FAULT_CLASS, String, qos.LATCHED, observed=False)
        self.det_codec = self.codec(topics.DETECTOR_STATUS_FIELDS)
        self.class_published: int | None = None  # the last class on /hydro/fault_class
        self.flag_msg = Bool()
        self.flag_published: bool | None = None  # the last I_m published on /hydro/fault_flag
        self.last: tuple | None = None  # (k, t, output) of the last sample
        self.last_k = -1
        self.processed = 0
        self.diag = Updater(self)  # published every diag_every samples (sample-counted)
        self.diag.add('hydro_ftc/detector', self._diagnose)
        self.diag.add('hydro_ftc/isolation', self._diagnose_isolation)
        self.create_service(Trigger, '~/clear', self._clear)
        self.create_service(Trigger, '~/repair', self._repair)
        self.diag.update()  # 'no sample yet'; also warms the path before the run

    def on_state(self, data: bytes) -> None:
        state = self.accept_state(data, self.last_k + 1)
        k = int(state.sample)
        rec = self.stage.update(state)
        self.pub_det.publish(self.det_codec.encode(*rec))  # first: the controller waits for it
        self.pub_res.publish(encode_float64(rec.residual))  # raw CDR: no message conversion
        if self.record_log is not None:
            self.record_log.add(rec)
        flag = rec.i_m > 0.5
        if flag != self.flag_published:
            self.flag_msg.data = flag
            self.pub_flag.publish(self.flag_msg)
            self.flag_published = flag
        if int(rec.fault_class) != self.class_published:
            self._publish_class(state.t_s, int(rec.fault_class))
        self.last_k = k
        self.last = (k, state.t_s, rec)
        self.processed += 1
        if k % self.diag_every == 0:
            self.diag.update()

    def _evidence(self):
        return isolation.evidence(self.stage.isolation_model, self.stage.isolation_state)

    def _publish_class(self, t_s, code):
        ev = self._evidence()
        msg = String()
        msg.data = json.dumps({'class': isolation.CLASSES[code], 't_s': t_s,
                               'run_id': self.run_id,  # analyze keeps its run's (issue 27)
                               'confidence': ev['confidence'], 'fault_size': ev['fault_size'],
                               'adapting_theta_hat': isolation.adaptation_flag(True, code),
                               'evidence': ev}, default=float)
        self.pub_class.publish(msg)
        self.class_published = code

    def _diagnose_isolation(self, st):
        if self.last is None:
            st.summary(Status.OK, 'no sample yet')
            return
        ev = self._evidence()
        cls = ev['class']
        if cls == 'none':
            st.summary(Status.OK, 'no fault isolated')
        else:
            st.summary(Status.WARN, f'isolated: {cls}')
        flow, force = ev['flow'], ev['force']
        for key, v in (('class', cls), ('decided_at_s', f"{ev['decided_at_s']:.6g}"),
                       ('confidence', f"{ev['confidence']:.3g}"),
                       ('fault_size', json.dumps(ev['fault_size'], default=float)),
                       ('flow_best', flow['best']),
                       ('flow_explained_best', f"{flow['explained_best']:.3g}"),
                       ('flow_rss_ratio', f"{flow['rss_ratio']:.3g}"),
                       ('flow_rms_residual_lpm', f"{flow['rms_residual_lpm']:.3g}"),
                       ('force_offset_n', f"{force['offset_n']:.3g}"),
                       ('friction_change', f"{force['friction_change']:.3g}"),
                       ('cavitation_samples', ev['cavitation_samples'])):
            st.add(key, v)

    def _diagnose(self, st):
        if self.last is None:
            st.summary(Status.OK, 'no sample yet')
            return
        k, t, out = self.last
        ratio = out.v3 / out.vr if out.vr > 0 else float('inf')
        if out.i_m > 0.5:
            st.summary(Status.ERROR, 'fault detected (I_m = 1)')
        elif ratio > self.warn_ratio:
            st.summary(Status.WARN, f'V3/Vr = {ratio:.3g} > warn_ratio {self.warn_ratio:g}')
        else:
            st.summary(Status.OK, 'V3 <= Vr')
        first = next((ts for ts, f in self.stage.transitions if f), None)
        for key, v in (
                ('sample', k), ('t_s', f'{t:.6g}'), ('V3', f'{out.v3:.6g}'),
                ('Vr', f'{out.vr:.6g}'), ('margin', f'{out.vr - out.v3:.6g}'),
                ('ratio', f'{ratio:.6g}'), ('I_m', int(out.i_m > 0.5)),
                ('no_decision', int(out.no_decision > 0.5)), ('data_gaps', self.stage.gaps),
                ('samples_missing', self.stage.missing),
                ('samples_outside_envelope', self.stage.outside),
                ('transitions', len(self.stage.transitions)),
                ('first_detection_s', 'none' if first is None else f'{first:.6g}'),
                # the last I_m change as the data dated it (a monitor opened late shows it)
                ('last_transition_t_s', f'{self.stage.transitions[-1][0]:.9g}'
                 if self.stage.transitions else 'none'),
                ('last_transition_i_m', int(self.stage.transitions[-1][1])
                 if self.stage.transitions else 'none')):
            st.add(key, v)

    def on_parameters(self, changed: dict) -> None:
        det = self.stage
        if 'detector.persistence_s' in changed:
            det.persistence_s = changed['detector.persistence_s']
        if 'detector.latch' in changed:
            det.latch = changed['detector.latch']
        if 'detector.warn_ratio' in changed:
            self.warn_ratio = changed['detector.warn_ratio']
        if 'detector.gap_holdoff_s' in changed:
            det.gap_holdoff_s = changed['detector.gap_holdoff_s']
        self.guard.log(f'detector parameters changed after sample {self.last_k}: {changed}')

    def _publish_flag_down(self):
        if self.flag_published:
            self.flag_msg.data = False
            self.pub_flag.publish(self.flag_msg)
            self.flag_published = False

    def _clear(self, request, response):
        was = self.stage.flag
        self.stage.clear()
        self._publish_flag_down()
        response.success = True
        response.message = (f'alarm cleared after sample {self.last_k}' if was
                            else 'no alarm was latched')
        return response

    def _repair(self, request, response):
        was = self.stage.repair()
        self._publish_flag_down()
        response.success = True
        response.message = (f'{"alarm cleared and " if was else ""}bound (42) restarted from '
                            f'sample {self.last_k + 1} (no decision for '
                            f'{self.stage.gap_holdoff_s:g} s)')
        self.get_logger().info(response.message)
        return response

    def health_values(self) -> list:
        return [('processed', self.processed), ('last_sample', self.last_k),
                ('samples_missing', self.stage.missing), ('data_gaps', self.stage.gaps),
                ('samples_outside_envelope', self.stage.outside),
                ('transitions', len(self.stage.transitions))]

    def caught_up(self, last_sample: int) -> bool:
        return self.last_k >= last_sample

    def end_of_run(self) -> None:
        self.diag.update()
        self.get_logger().info(f'end of run: processed {self.processed} samples; missing '
                               f'{self.stage.missing}; outside the loop envelope (no '
                               f'decision, bound restarted) {self.stage.outside}; rejected inputs: '
                               f'{self.inputs.as_text() or "none"}; slow-path '
                               f'decodes: state {self.state_codec.fallbacks}')


def main(args: list[str] | None = None) -> None:
    """Console script ``detector``."""
    raise SystemExit(run_node(DetectorNode, DetectorNode.NAME, args))


if __name__ == '__main__':
    main()
