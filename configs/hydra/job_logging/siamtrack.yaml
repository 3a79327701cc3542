# siamtrack's job log (train, track, eval): every message on the console as its text alone (warnings as
# "warning: ..."), and with time, logger and level in <run dir>/<app>.log (train.log, track.log, eval.log).
version: 1
formatters:
  console:
    '()': siamtrack.logs.ConsoleFormatter
  file:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: console
    stream: ext://sys.stdout
  file:
    class: logging.FileHandler
    formatter: file
    filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
root:
  level: INFO
  handlers: [console, file]
disable_existing_loggers: false
