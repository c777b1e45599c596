# Replay of recorded episodes (node `replay`): play, list, re-simulate, render.
replay:
  ros__parameters:
    bag: ""                     # the bag to replay, its folder or .mcap file (required: -p bag:=runs/<run>/episodes)
    episode: all                # all | 4 | 3-7 | 1,3-5,final (numbers as the learner prints them)
    rate: 1.0                   # playback speed; 1.0 = recorded timing
    loop: false                 # play the selection again and again
    list: false                 # print the episodes (return, success, t_c, miss) and exit
    info: false                 # print what ros2 bag info prints, then the episodes, and exit
    resimulate: false           # re-run the recorded weights on the simulated arm, print the ball path's departure
    video: ""                   # folder: render the selected episodes (GIF/MP4 + key-frame PNG) and exit
    topics: ""                  # comma-separated topics to play; "" = every recorded topic
    clock: true                 # publish /clock with the recorded time
    wait_for: ""                # comma-separated topics: start once each has a subscriber (<= 30 s)
    start_delay: 0.5            # s before playing (discovery)
    sim_overrides: "{}"         # JSON overrides of config/sim.yaml for resimulate, e.g. '{"string.length": 0.35}'
    dmp_file: ""                # DMP file for resimulate; "" = the one recorded with the episode
    video_format: gif           # gif (Pillow) | mp4 (needs imageio-ffmpeg)
    video_speed: 0.5            # video speed relative to real time (0.5 = slow motion)
    video_fps: 25.0
    video_width: 640
    video_height: 480
    live_view: false            # play: also serve the episodes to Foxglove (docs/usage.md, Live view)
    live_view.port: 8765        # TCP port of the live view; 0 = a free one (printed at start-up); in use -> exit 2
    live_view.host: 127.0.0.1   # bind address; anything but localhost: warned, the protocol has no authentication
