"""The judges of predicted grasps: whether a grasp in a test scene counts as a success.

* :mod:`.analytic`: the analytic check on the true scene (collision, an object between the
  fingers, Q_c > 0: the rule that made the labels), RAHP's default judge;
* :mod:`.simulated`: simulated execution by the clutter simulator's floating gripper
  (``rahp.judge=sim``; it loads pybullet, so import it from its module only where it runs);
* :mod:`.scenes`: the true scene of a dataset sample (objects in their poses) and a dataset's
  labelling settings, which both judges check against.

Import each from its module (``from graspnet2.eval.judges.analytic import GraspCheckConfig``):
this package imports none of them, so the analytic judge never loads pybullet.
"""
