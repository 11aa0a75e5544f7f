-- round-robin over the GET endpoints of the latency benchmark
local paths = {"/api/v1/health", "/api/v1/jobs", "/api/v1/jobs/1", "/api/v1/jobs/1/history?limit=100",
  "/api/v1/tasks", "/api/v1/thermal-models", "/api/v1/thermal-models/1", "/api/v1/robots"}
local i = 0
request = function()
  i = i + 1
  return wrk.format("GET", paths[(i % #paths) + 1])
end
