function p = dse_problem(A, C, edges, varargin)
  % dse_problem  The problem document of the dse service, as a struct, from MATLAB data.
  %
  %   p = dse_problem(A, {C_1, ..., C_N}, edges)
  %   p = dse_problem(A, C, edges, 'B', B, 'Nodes', {'a', 'b', ...}, 'Options', struct('max_iterations', 50))
  %
  %   A      n×n state matrix
  %   C      1×N cell array of output matrices C_i (p_i×n); [] (or zeros(0, n)) for a relay node
  %   edges  m×2 array of node numbers 1..N, one row [source target] per edge: target receives
  %          source's estimate every step ([] for none); or an m×2 cell array of node names
  %   'B'       n×m input matrix (omitted from the document when not given)
  %   'Nodes'   node names, a cellstr (or string array, or numbers) of N ids; default '1', ..., 'N'
  %   'Options' a struct of design options (max_iterations, tolerance, margin, objective, noise, ...)
  %
  % p.system.A, p.system.B and p.nodes(i).C stay MATLAB matrices; DseClient.submit (and
  % DseClient.encode) write each as the list of rows the document needs, whatever its shape.
  % See also DseClient.

  opts = struct('B', [], 'Nodes', [], 'Options', []);
  if mod(numel(varargin), 2) ~= 0
    error('dse_problem:usage', 'options come as name-value pairs: ''B'', ''Nodes'', ''Options''');
  end
  known = fieldnames(opts);
  for k = 1:2:numel(varargin)
    match = find(strcmpi(char(varargin{k}), known));
    if isempty(match)
      error('dse_problem:usage', 'unknown option ''%s''; known: B, Nodes, Options', char(varargin{k}));
    end
    opts.(known{match}) = varargin{k + 1};
  end

  if ~(isnumeric(A) || islogical(A)) || ndims(A) > 2
    error('dse_problem:usage', 'A must be a numeric matrix');
  end
  if ~iscell(C)
    if isnumeric(C)
      C = {C};  % a single node
    else
      error('dse_problem:usage', 'C must be a cell array {C_1, ..., C_N}');
    end
  end
  N = numel(C);

  if isempty(opts.Nodes)
    names = arrayfun(@(i) sprintf('%d', i), 1:N, 'UniformOutput', false);
  elseif isnumeric(opts.Nodes)
    names = arrayfun(@(i) sprintf('%d', i), opts.Nodes(:)', 'UniformOutput', false);
  else
    names = cellstr(opts.Nodes);
    names = names(:)';
  end
  if numel(names) ~= N
    error('dse_problem:usage', '''Nodes'' has %d names but C has %d matrices', numel(names), N);
  end

  p = struct();
  p.system = struct('A', double(A));
  if ~isempty(opts.B)
    p.system.B = double(opts.B);
  end

  nodes = struct('id', names, 'C', []);
  for i = 1:N
    nodes(i).C = double(C{i});
  end
  p.nodes = nodes;

  if isempty(edges)
    p.edges = struct('source', {}, 'target', {});
  elseif iscell(edges)
    if size(edges, 2) ~= 2
      error('dse_problem:usage', 'edges must have two columns, [source target]');
    end
    p.edges = struct('source', cellfun(@char, edges(:, 1)', 'UniformOutput', false), ...
                     'target', cellfun(@char, edges(:, 2)', 'UniformOutput', false));
  else
    if size(edges, 2) ~= 2
      error('dse_problem:usage', 'edges must be an m×2 array [source target] of node numbers');
    end
    bad = edges ~= round(edges) | edges < 1 | edges > N;
    if any(bad(:))
      [row, ~] = find(bad, 1);
      error('dse_problem:usage', 'edges(%d, :) = [%s] has a node number not in 1..%d', row, num2str(edges(row, :)), N);
    end
    p.edges = struct('source', names(edges(:, 1)'), 'target', names(edges(:, 2)'));
  end

  if ~isempty(opts.Options)
    if ~isstruct(opts.Options)
      error('dse_problem:usage', '''Options'' must be a struct, e.g. struct(''max_iterations'', 50)');
    end
    p.options = opts.Options;
  end
end
