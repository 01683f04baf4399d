"""Sox: the homeokinetic controller of "The Playful Machine" (Der & Martius), as LpzRobots.

The rule (equations in :mod:`.rule`) follows LpzRobots' C++ ``Sox`` (selforg, commit
7e1ef15e) as described in tests/controllers/golden/README.md, and reproduces its golden
trajectories to ~1e-15. :mod:`.kernel` is the compiled step, :mod:`.controller` the
class, its settings and the LpzRobots adapter.

Quirks of the reference, and what we do with them:

Copied, because they change the trajectory and matching LpzRobots is the point:

* Act first, then learn: the motors of a call come from the parameters before that
  call's update, and learning starts at the 11th call (when the ring buffers of length
  10 are full; the first 10 calls only act).
* The ring buffers have a fixed length of 10, LpzRobots' default ``buffersize``. It sets
  when learning starts and the largest s4avg and s4delay (9), so it is not a setting;
  the adapter refuses another buffersize.
* s4avg is an exponential smoothing x_s += (x - x_s)/s4avg starting from x_s = 0, not a
  window mean; so it is only a rate and may change at run time. LpzRobots clamps s4avg
  and s4delay to [1, 9] where it uses them: our settings only accept 1..9, and the
  adapter clamps LpzRobots' values as the C++ would.
* The model A learns towards the recomputed y_r + causeaware * eta (y_r = g(C x + h)
  without creativity, eta = pinv(A) xi), not towards the executed y. So the motors
  recorded by ``set_sent_motors`` (e.g. with motor noise) reach the rule only through
  xi = x' - (A y_c + b + S x), whose y_c is read from the motor buffer.
* S is used in xi and in L = A diag(g') C + S even when extended_model is false; it then
  stays at its initial 0.05 I.
* causeaware defaults to 0.01 with the extended model and to 0 without it (LpzRobots
  sets the default from useExtendedModel). Ours is ``causeaware = None`` ("LpzRobots'
  default for the model in use"); a number overrides it.
* The damping terms: A += clip(damping (I - A)^3) and C += clip(damping (1.2 I - C)^3),
  each computed with the matrix already updated in that step, S decays by
  10 damping S and b by damping b inside their (clipped) updates; the cubic terms are
  skipped when damping = 0. The fixed anchors are A_nat = I and C_nat = 1.2 I.
* Every other term of a step is computed from the state before the step; eps_a = 0
  (eps_c = 0) freezes A, S, b (C, h), damping included.
* pinv as the README defines it: M^T (M M^T)^-1 or (M^T M)^-1 M^T, which for the square
  L squares its condition number; when that inverse is not finite, 1e-8 is added to the
  Gram diagonal and it is inverted again. The plain inverses of pseudo 1-3 are not
  regularised.
* Logarithmic scales the controller update by 0.1 / (v.v + 0.001).
* v_avg, used by creativity, is a running mean v_avg += 0.1 (v - v_avg).

Declined, with the reason:

* Inverses are applied by solving with an LU factorisation with partial pivoting instead
  of forming the adjugate (2x2, 3x3) or an unpivoted LU inverse: the same numbers to
  rounding (the golden cases agree to ~1e-15), fewer operations, and stable for the
  non-symmetric matrices of pseudo 1-3 where an unpivoted LU can divide by a tiny pivot.
  The pinv fallback is taken when the factorisation meets a zero or non-finite pivot,
  which is when the explicit inverse would have had NaN/Inf.
* A learning step whose terms (xi, eta, v, chi, mu, eps) are not all finite changes
  nothing and is counted (``rejected_updates``); LpzRobots would write NaN into its
  state and never recover.
* Non-finite sensor input is rejected with a SensorError and changes nothing (or, with
  skip_nonfinite, the last motors are held and a skipped step is counted); LpzRobots
  would take it into its buffers.
* Teaching (useTeaching, gamma_teaching, setMotorTeaching) is not implemented; the
  adapter refuses useTeaching = true.
* The update clips (0.1 for A, S, b; 0.05 for C, h) are settings, clip_model and
  clip_controller, with LpzRobots' values as defaults.
"""

from homeokinesis.controllers.sox.controller import LPZROBOTS, Sox, SoxConfig, adapter

__all__ = ["LPZROBOTS", "Sox", "SoxConfig", "adapter"]
