# The SARSA swing-up + analytic catch (node `sarsa_learner`, and ballcup_ros.learning.swingup.learn_sarsa).
# Units: SI (m, s, rad). Validated at start-up by ballcup_ros.learning.swingup.SARSA_SCHEMA (docs/sarsa.md).
sarsa_learner:
  ros__parameters:
    episodes: 300               # learning episodes (the whole run's total)
    seed: 0                     # seeds the run's numpy Generator (exploration); recorded with the results
    output_dir: runs            # a new folder per run: <output_dir>/<date-time>-sarsa-seed<seed>/
    use_sim: true               # true: sim and torque in this process; false: the running graph
    sim_overrides: "{}"         # JSON of config/sim.yaml overrides for the embedded sim, e.g. '{"string.length": 0.35}'
    record: true                # MCAP bag of every episode in the run folder
    batch: 1                    # only 1: SARSA learns inside one episode (the learner's batch is for PoWER & co.)
    robot_timeout: 10.0         # s: no /joint_states at start-up, or the robot gone mid-run -> exit 1
    evaluate_final: true        # one greedy episode (no exploration, no learning) at the end
    q_table_in: ""              # start from this saved table (.npz); "" = q_init everywhere
    q_table_out: ""             # where to save the table; "" = <run folder>/q_table.npz
    # -- SARSA --------------------------------------------------------------------------------
    alpha: 0.2                  # learning rate
    gamma: 0.98                 # discount per decision
    epsilon: 0.1                # exploration probability in the first episode ...
    epsilon_decay: 0.99         # ... times this per episode ...
    epsilon_min: 0.01           # ... down to this
    lam: 0.8                    # eligibility-trace decay (0 = one-step SARSA)
    traces: replacing           # replacing | accumulating
    q_init: 0.0                 # initial value of every table entry
    # -- the task -----------------------------------------------------------------------------
    decision_period: 0.05       # s between SARSA decisions (the action is held in between)
    accelerations: [-6.0, -3.0, 0.0, 3.0, 6.0]   # m/s^2, the 5 cup accelerations along `direction`
    direction: [0.0, 1.0, 0.0]  # world direction of the swing-up (sideways: the arm has room both ways)
    x_limit: 0.25               # m: the cup leaving +-x_limit of its start ends the episode (penalty)
    swing_timeout: 4.0          # s of swing-up without a hand-off end the episode
    bins:                       # inner bin edges (values beyond the outer edges go to the outer bins)
      x: [-0.08, 0.08]                          # m, cup position along `direction` (3 bins)
      xd: [-0.3, 0.3]                           # m/s, cup velocity (3 bins)
      phi: [-1.5, -0.75, 0.0, 0.75, 1.5]        # rad, ball angle from the cup's downward axis (6 bins)
      phid: [-6.0, -2.5, 0.0, 2.5, 6.0]         # rad/s, its rate (6 bins)  -> 3*3*6*6 = 324 states
    reward:
      energy: 2.0               # weight of the shaping w (gamma Phi(s') - Phi(s)), Phi = swing energy (1 = top at rest)
      progress: 0.0             # per unit of new maximum ball height over the anchor (in string lengths)
      handoff: 1.0              # the ball reaches a ballistic flight whose apex is above the rim
      catch: 2.0                # times the rim reward exp(-100 d^2) of the episode
      success: 5.0              # ball in the cup throughout the last 0.5 s
      workspace: -1.0           # the cup left +-x_limit
      timeout: -1.0             # no hand-off within swing_timeout
    centring:                   # a spring-damper added to every action: a = a_i - kp x - kd xd
      kp: 5.0                   # 1/s^2
      kd: 2.0                   # 1/s
    catch:
      apex_margin: 0.10         # m: hand off when the slack ball's apex is this far above the rim
      slack_margin: 0.005       # m: the string counts as slack this much shorter than at rest
      hold_time: 1.0            # s after the predicted crossing before the episode ends
      max_acceleration: 15.0    # m/s^2, limit of the catching motion (horizontal)
      min_horizon: 0.04         # s, shortest time-to-go the catch plans with
      velocity_match: 1.0       # fraction of the ball's horizontal velocity the cup has at the crossing
      max_velocity: 1.5         # m/s, limit of that matched velocity
