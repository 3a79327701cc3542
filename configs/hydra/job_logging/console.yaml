# For apps that write no run folder (export, import, siamtrack-data, siamtrack-bench): the console only,
# each message as its text alone (warnings as "warning: ..."); no log file.
version: 1
formatters:
  console:
    '()': siamtrack.logs.ConsoleFormatter
handlers:
  console:
    class: logging.StreamHandler
    formatter: console
    stream: ext://sys.stdout
root:
  level: INFO
  handlers: [console]
disable_existing_loggers: false
