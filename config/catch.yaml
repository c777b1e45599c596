# The model-based catch (ballcup_ros.task.catch): after the DMP's swing-up, the ball's flight is fitted
# as a ballistic point mass and the cup is moved to where it comes down through the rim. The dmp node and
# the learner take these as catch.* parameters. Units: SI (m, s, rad). Validated by
# ballcup_ros.task.catch.settings.CATCH_SCHEMA.
catch:
  ros__parameters:
    catch:
      mode: model              # model | none (the DMP alone, open loop)
      dry_run: false           # compute and record the correction, send the DMP's reference unchanged
      slack_margin: 0.005      # m: the ball this much closer to the anchor than the string's rest length: slack
      apex_margin: 0.02        # m: the predicted apex must clear the rim by this for a hand-off
      min_samples: 8           # ball samples since the string went slack before the fit is used
      min_flight: 0.02         # s those samples must span
      max_residual: 0.005      # m RMS: a fit worse than this is not a free flight (no hand-off)
      max_crossing_std: 0.02   # m (1 sigma): a crossing predicted less surely is not acted on yet
      aim_height: 0.02         # m: the ball's centre through the rim centre this far above the rim plane
      max_drop: 0.15           # m the cup may go below the DMP's rim path
      max_rise: 0.06           # m the cup may go above it
      max_offset: 0.2          # m, longest horizontal correction
      arrive_early: 0.02       # s: the correction is at rest this long before the crossing
      freeze_time: 0.04        # s before the crossing from which the correction is no longer re-planned
      min_horizon: 0.06        # s: a correction needs at least this long to be planned
      max_acceleration: [40.0, 40.0, 60.0, 60.0, 120.0, 120.0, 150.0]   # rad/s^2 per joint, the correction's
      max_pose_age: 0.04       # s: a newest ball sample older than this during the flight: stale
      decay_time: 0.3          # s for a stale correction to return to the DMP's path
      ik_damping: 0.01         # damped least-squares lambda of the rim's inverse kinematics
