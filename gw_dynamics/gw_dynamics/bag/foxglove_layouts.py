"""Foxglove layouts of a gw-pointing run (``docs/foxglove/*.json``), built with the
foxglove-sdk's own layout model (``foxglove.layouts``) on the topics and fields the nodes
publish, so that a layout and the messages cannot drift apart (a test regenerates them).

``python -m gw_dynamics.bag.foxglove_layouts DIR`` writes them. They open on a bag (Foxglove:
Open local file) or a live run (``scripts/run.sh --foxglove``: Open connection). They plot
what the flight software and the truth publish, and ``errors`` the live view's ground-side
errors against the truth (``/gw/live/sc_X/attitude_errors``, the bridge's: not in a bag; for a
bag the report's figures, ``scripts/report.sh``), and ``constellation`` the live view's 3D
scene of the spacecraft and their arms (``/gw/live/constellation``, also the bridge's).
"""
from __future__ import annotations

import sys
from pathlib import Path

SPACECRAFT = ('a', 'b', 'c')
AXES = (('x', 0), ('y', 1), ('z', 2))
BENCH_OF = {('a', 1): 'A-B', ('a', 2): 'C-A', ('b', 1): 'B-C', ('b', 2): 'A-B', ('c', 1): 'C-A',
            ('c', 2): 'B-C'}


def _plot(fl, title: str, series: list[tuple[str, str]], y_label: str | None = None):
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=v, label=lab,
                             timestamp_method='receiveTime' if v.startswith('/gw/live/') else 'headerStamp')
               for v, lab in series],
        show_legend=True, legend_display='top', is_synced=True, x_axis_val='timestamp',
        **({'y_axis_label': y_label} if y_label else {})))


def _split(fl, direction: str, panels: list):
    return fl.SplitContainer(direction=direction,
                             items=[fl.SplitItem(proportion=1, content=p) for p in panels])


def layouts() -> dict[str, object]:
    """name -> foxglove.layouts.Layout."""
    import foxglove.layouts as fl
    out = {}
    # the paper's Fig 9: attitude as the star tracker measures it, the truth and the estimate
    # (quaternion vector parts of q_bi: half the rotation from the inertial frame per axis)
    per_sc = []
    for sc in SPACECRAFT:
        S = sc.upper()
        per_sc.append(_split(fl, 'row', [
            _plot(fl, f'SC {S} attitude, q_bi.{ax}: measured, true, estimated', [
                (f'/sc_{sc}/sensors/frame.star_tracker.q_bi_meas.{ax}', 'measured (star tracker)'),
                (f'/sc_{sc}/plant/truth.q_bi.{ax}', 'true'),
                (f'/sc_{sc}/navigation/solution.q_bi_est.{ax}', 'estimated')])
            for ax, _ in AXES]))
    out['attitude'] = fl.Layout(content=_split(fl, 'column', per_sc))
    # Fig 10: the estimation and measurement errors against the truth, per axis and spacecraft
    # (the bridge's ground-side channel, gw_dynamics.bag.live.ErrorPairs: live views only)
    from gw_dynamics.bag.live import errors_topic
    out['errors'] = fl.Layout(content=_split(fl, 'column', [
        _split(fl, 'row', [
            _plot(fl, f'SC {sc.upper()} about {ax}_b: errors against the truth [rad]', [
                (f'{errors_topic(sc)}.measurement_error_rad[{i}]', 'measurement (star tracker)'),
                (f'{errors_topic(sc)}.estimation_error_rad[{i}]', 'estimation')])
            for ax, i in AXES])
        for sc in SPACECRAFT]))
    # Fig 11: the pointing error DFACS works on (attitude and MOSA2), per spacecraft
    out['pointing'] = fl.Layout(content=_split(fl, 'column', [
        _split(fl, 'row', [
            _plot(fl, f'SC {sc.upper()} attitude pointing error (on board) [rad]',
                  [(f'/sc_{sc}/navigation/solution.att_err_rad[{i}]', f'about {ax}_b')
                   for ax, i in AXES]),
            _plot(fl, f'SC {sc.upper()} MOSA2 pointing error and commanded torque',
                  [(f'/sc_{sc}/navigation/solution.alpha_mosa2_err_rad', 'MOSA2 error [rad]'),
                   (f'/sc_{sc}/dfacs/cmd.t_mosa2_nm', 'MOSA2 torque [N m]')])])
        for sc in SPACECRAFT]))
    # point-ahead angles (eqs 9-11) and the PAAM as set, per bench
    out['paa'] = fl.Layout(content=_split(fl, 'column', [
        _split(fl, 'row', [
            _plot(fl, f'SC {sc.upper()} point-ahead angle per bench [rad]',
                  [(f'/sc_{sc}/navigation/solution.paa_rad[0]', 'bench 1'),
                   (f'/sc_{sc}/navigation/solution.paa_rad[1]', 'bench 2')]),
            _plot(fl, f'SC {sc.upper()} PAAM as set (truth) [rad]',
                  [(f'/sc_{sc}/plant/truth.paam_rad[{i}]', lab) for i, lab in
                   enumerate(('bench 1 in-plane', 'bench 1 out-of-plane', 'bench 2 in-plane',
                              'bench 2 out-of-plane'))])])
        for sc in SPACECRAFT]))
    # section 3.1: the acquisition state of every link end, and the on-board FDIR events
    ends = [fl.StateTransitionsSeries(
        value=f'/sc_{sc}/navigation/acquisition{{bench=={b}}}.state_name',
        label=f'{sc.upper()}{b} ({BENCH_OF[(sc, b)]})', timestamp_method='headerStamp')
        for sc in SPACECRAFT for b in (1, 2)]
    out['links_and_fdir'] = fl.Layout(content=_split(fl, 'column', [
        fl.StateTransitionsPanel(title='laser link acquisition: state of each link end',
                                 config=fl.StateTransitionsConfig(paths=ends, is_synced=True,
                                                                  show_legend=True)),
        _split(fl, 'row', [fl.RawMessagesPanel(title=f'SC {sc.upper()} FDIR events',
                                               config=fl.RawMessagesConfig(
                                                   topic_path=f'/sc_{sc}/fdir/events'))
                           for sc in SPACECRAFT])]))
    # the constellation in 3D (the bridge's ground-side scene, gw_dynamics.bag.live.Constellation:
    # live views only) beside the acquisition states
    from gw_dynamics.bag.live import CONSTELLATION_TOPIC, SCENE_FRAME
    out['constellation'] = fl.Layout(content=_split(fl, 'row', [
        fl.ThreeDeePanel(title='the constellation (1 unit = 1e6 km, frame i axes about the '
                               'centroid): arms by acquisition state, the Sun\'s direction',
                         config=fl.ThreeDeeConfig(
                             follow_tf=SCENE_FRAME, fixed_frame=SCENE_FRAME,
                             follow_mode='follow-position',
                             camera_state=fl.ThreeDeeCameraState(distance=9.0, perspective=True,
                                                                 phi=50.0),
                             topics={CONSTELLATION_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(
                                 visible=True)})),
        fl.StateTransitionsPanel(title='laser link acquisition: state of each link end',
                                 config=fl.StateTransitionsConfig(paths=ends, is_synced=True,
                                                                  show_legend=True))]))
    return out


def write(directory: Path) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, lay in layouts().items():
        p = directory / f'{name}.json'
        p.write_text(lay.to_json() + '\n')
        paths.append(p)
    return paths


if __name__ == '__main__':
    for p in write(Path(sys.argv[1] if len(sys.argv) > 1 else 'docs/foxglove')):
        print(p)
