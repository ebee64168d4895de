classdef DseClient < handle
  % DseClient  A client of the dse design service, for MATLAB and GNU Octave 7+.
  %
  %   c = DseClient('http://127.0.0.1:8000')
  %   c = DseClient(url, 'ApiKey', key, 'Timeout', 30)
  %
  %   id = c.submit(problem)      % POST /designs; problem: a struct or a JSON file's path
  %   d  = c.wait(id)             % poll GET /designs/{id} until succeeded, failed or cancelled
  %   g  = c.gains(id)            % GET /designs/{id}/gains?format=mat, loaded: g.W, g.L_<node>, g.M_<s>_<t>, g.S, ...
  %   r  = c.result(id)           % GET /designs/{id}/result (RESULT.json)
  %   s  = c.simulate(id, steps)  % POST /designs/{id}/simulations
  %   d  = c.design(id)           % GET /designs/{id}, once
  %   d  = c.cancel(id)           % POST /designs/{id}/cancel
  %
  % Name-value options of the constructor:
  %   'ApiKey'    sent as "Authorization: Bearer <key>" (services started with DSE_API_KEYS)
  %   'Timeout'   seconds one HTTP request may take (default 30)
  %   'Transport' 'auto' (default), 'matlab' (matlab.net.http) or 'curl' (the curl program).
  %               'auto' is 'curl' in GNU Octave and wherever matlab.net.http is missing.
  %
  % Every answer the service refuses (4xx, 5xx) raises an error whose identifier is
  % 'DseClient:http<status>' and whose message holds the problem+json title, detail and each
  % invalid field (errors[].field, errors[].message); c.LastError keeps that body as a struct.
  %
  % Matrices of the problem (system.A, system.B, nodes(i).C, adjacency, matrices in options) may be
  % ordinary MATLAB matrices: submit writes each as the list of rows the document needs, whatever
  % its shape (a scalar A as [[a]], a 1×n C as [[...]], an empty C, a relay node, as []).
  % See also dse_problem.

  properties (SetAccess = private)
    Url        % base URL of the service, without a trailing slash
    Timeout    % seconds per HTTP request
    Transport  % 'matlab' or 'curl'
  end

  properties (SetAccess = private, Hidden)
    ApiKey = ''
  end

  properties (SetAccess = private)
    LastError = struct()  % the problem+json body of the last refused request
  end

  methods
    function obj = DseClient(url, varargin)
      if nargin < 1 || ~DseClient.is_text(url)
        error('DseClient:usage', 'DseClient(url, ...): url must be text, e.g. ''http://127.0.0.1:8000''');
      end
      opts = DseClient.options(varargin, struct('ApiKey', '', 'Timeout', 30, 'Transport', 'auto'));
      url = char(url);
      while ~isempty(url) && url(end) == '/'
        url = url(1:end-1);
      end
      obj.Url = url;
      obj.ApiKey = char(opts.ApiKey);
      obj.Timeout = double(opts.Timeout);
      transport = lower(char(opts.Transport));
      if strcmp(transport, 'auto')
        if DseClient.has_matlab_http()
          transport = 'matlab';
        else
          transport = 'curl';
        end
      end
      if ~any(strcmp(transport, {'matlab', 'curl'}))
        error('DseClient:usage', 'Transport must be ''auto'', ''matlab'' or ''curl'', not ''%s''', transport);
      end
      obj.Transport = transport;
    end

    function id = submit(obj, problem, varargin)
      % id = c.submit(problem)  Queue a design; problem is a struct (see dse_problem) or a JSON file's path.
      % c.submit(problem, 'IdempotencyKey', key) makes a retry return the same design.
      opts = DseClient.options(varargin, struct('IdempotencyKey', ''));
      if DseClient.is_text(problem)
        path = char(problem);
        if exist(path, 'file') ~= 2
          error('DseClient:usage', 'submit: there is no file ''%s''', path);
        end
        body = DseClient.read_text(path);
      elseif isstruct(problem)
        body = DseClient.encode(problem);
      else
        error('DseClient:usage', 'submit: give a problem struct or the path of a problem JSON file');
      end
      headers = {};
      if ~isempty(opts.IdempotencyKey)
        headers = {'Idempotency-Key', char(opts.IdempotencyKey)};
      end
      answer = obj.request('POST', '/designs', body, headers);
      id = answer.id;
    end

    function d = design(obj, id)
      % d = c.design(id)  The design's status, outcome and latest progress (GET /designs/{id}).
      d = obj.request('GET', sprintf('/designs/%d', id));
    end

    function d = wait(obj, id, varargin)
      % d = c.wait(id)  Poll until the design has succeeded, failed or been cancelled, printing its progress.
      % Name-value: 'Timeout' seconds (default 600; an error after it), 'Interval' seconds between polls
      % (default 1), 'Verbose' (default true).
      opts = DseClient.options(varargin, struct('Timeout', 600, 'Interval', 1, 'Verbose', true));
      started = tic;
      last = '';
      while true
        d = obj.design(id);
        line = DseClient.progress_line(d);
        if opts.Verbose && ~strcmp(line, last)
          fprintf('%s\n', line);
          last = line;
        end
        if any(strcmp(d.status, {'succeeded', 'failed', 'cancelled'}))
          return;
        end
        if toc(started) + opts.Interval > opts.Timeout
          error('DseClient:timeout', 'design %d is still %s after %g s (wait''s Timeout); c.wait(%d) again to keep waiting', ...
                id, d.status, opts.Timeout, id);
        end
        pause(opts.Interval);
      end
    end

    function g = gains(obj, id)
      % g = c.gains(id)  The verified gains as the service's .mat file, loaded: W, L_<node>, M_<source>_<target>,
      % S, A, B, C_<node>, node_ids, edges, node_variables (the L_/C_ names of node i in row i), edge_variables.
      % An error (409) unless the design succeeded as feasible.
      file = [tempname() '.mat'];
      cleanup = onCleanup(@() DseClient.remove(file));
      obj.request('GET', sprintf('/designs/%d/gains?format=mat', id), '', {}, file);
      g = load(file);
    end

    function r = result(obj, id)
      % r = c.result(id)  RESULT.json of the design: outcome, history, verification, certificate, gains.
      r = obj.request('GET', sprintf('/designs/%d/result', id));
    end

    function s = simulate(obj, id, steps, varargin)
      % s = c.simulate(id, steps)  Error norms ||x(t) - x_i(t)|| for t = 0..steps (POST /designs/{id}/simulations).
      % Further fields of the request as name-value pairs or a struct: 'seed', 'x0', 'xhat0', 'input',
      % 'trajectories', 'noise', 'link_loss', 'runs'. s.error_norms has one field per node (jsondecode makes
      % node '1' the field x1); s.norms is the same as a (steps+1)×N matrix, one column per node in order.
      fields = struct('steps', steps);
      if numel(varargin) == 1 && isstruct(varargin{1})
        extra = varargin{1};
        names = fieldnames(extra);
        values = struct2cell(extra);
      else
        if mod(numel(varargin), 2) ~= 0
          error('DseClient:usage', 'simulate: give the request''s further fields as name-value pairs');
        end
        names = varargin(1:2:end);
        values = varargin(2:2:end);
      end
      for k = 1:numel(names)
        name = lower(char(names{k}));
        value = values{k};
        if any(strcmp(name, {'x0', 'xhat0', 'input'})) && isnumeric(value) && ~isscalar(value)
          if isvector(value)
            value = num2cell(double(value(:)'));
          else
            value = DseClient.rows(value);
          end
        else
          value = DseClient.plain(value);
        end
        fields.(name) = value;
      end
      s = obj.request('POST', sprintf('/designs/%d/simulations', id), jsonencode(fields));
      if isfield(s, 'error_norms') && isstruct(s.error_norms)
        columns = struct2cell(s.error_norms);
        s.norms = zeros(s.steps + 1, numel(columns));
        for k = 1:numel(columns)
          s.norms(:, k) = double(columns{k}(:));
        end
      end
    end

    function d = cancel(obj, id)
      % d = c.cancel(id)  Cancel a design (POST /designs/{id}/cancel).
      d = obj.request('POST', sprintf('/designs/%d/cancel', id), '');
    end

    function answer = request(obj, method, path, body, headers, file)
      % answer = c.request(method, path, body, headers, file)  One HTTP request to the service.
      % body: JSON text ('' for none); headers: {name, value, ...}; file: where to save a binary answer
      % (answer is then the path). A JSON answer is returned decoded (jsondecode). Refusals raise errors.
      if nargin < 4, body = ''; end
      if nargin < 5, headers = {}; end
      if nargin < 6, file = ''; end
      if ~isempty(obj.ApiKey)
        headers = [headers, {'Authorization', ['Bearer ' obj.ApiKey]}];
      end
      url = [obj.Url path];
      if strcmp(obj.Transport, 'matlab')
        [status, bytes] = obj.send_matlab(method, url, body, headers);
      else
        [status, bytes] = obj.send_curl(method, url, body, headers);
      end
      if status < 200 || status >= 300
        obj.refused(method, path, status, bytes);
      end
      if ~isempty(file)
        fid = fopen(file, 'w');
        if fid < 0
          error('DseClient:io', 'cannot write %s', file);
        end
        fwrite(fid, bytes, 'uint8');
        fclose(fid);
        answer = file;
      elseif isempty(bytes)
        answer = struct();
      else
        answer = jsondecode(DseClient.utf8(bytes));
      end
    end
  end

  methods (Access = private)
    function [status, bytes] = send_curl(obj, method, url, body, headers)
      % The curl program: Octave's webwrite cannot POST a raw JSON body (it form-encodes its data).
      out = tempname();
      cleanup_out = onCleanup(@() DseClient.remove(out));
      lines = {};
      for k = 1:2:numel(headers)
        lines{end+1} = sprintf('%s: %s', headers{k}, headers{k+1}); %#ok<AGROW>
      end
      args = {'curl', '-sS', '-X', method, '--max-time', sprintf('%g', obj.Timeout), '-o', out, '-w', '%{http_code}'};
      if ~isempty(body)
        in = tempname();
        cleanup_in = onCleanup(@() DseClient.remove(in));
        DseClient.write_bytes(in, unicode2native(body, 'UTF-8'));
        args = [args, {'--data-binary', ['@' in]}];
        lines{end+1} = 'Content-Type: application/json';
      end
      if ~isempty(lines)
        % The headers from a file (curl -H @file), so that an API key never shows in the process list.
        head = tempname();
        cleanup_head = onCleanup(@() DseClient.remove(head));
        DseClient.write_bytes(head, unicode2native(sprintf('%s\n', lines{:}), 'UTF-8'));
        args = [args, {'-H', ['@' head]}];
      end
      args{end+1} = url;
      quoted = cell(size(args));
      for k = 1:numel(args)
        quoted{k} = DseClient.shell_quote(args{k});
      end
      [code, output] = system([strjoin(quoted, ' ') ' 2>&1']);
      if code ~= 0
        if code == 127
          error('DseClient:curl', 'the curl program is needed (it is not on PATH): install curl, or use MATLAB');
        end
        error('DseClient:connection', '%s %s failed: %s', method, url, strtrim(regexprep(output, '\d{3}\s*$', '')));
      end
      found = regexp(output, '(\d{3})\s*$', 'tokens', 'once');
      if isempty(found)
        error('DseClient:connection', '%s %s: no HTTP status from curl: %s', method, url, strtrim(output));
      end
      status = str2double(found{1});
      bytes = DseClient.read_bytes(out);
    end

    function [status, bytes] = send_matlab(obj, method, url, body, headers)
      % MATLAB's HTTP interface: unlike webread/webwrite it returns the body of a 4xx, the problem+json.
      fields = matlab.net.http.HeaderField.empty;
      for k = 1:2:numel(headers)
        fields(end+1) = matlab.net.http.HeaderField(headers{k}, headers{k+1}); %#ok<AGROW>
      end
      message = matlab.net.http.RequestMessage(upper(method));
      if ~isempty(body)
        fields(end+1) = matlab.net.http.HeaderField('Content-Type', 'application/json');
        payload = matlab.net.http.MessageBody();
        payload.Payload = unicode2native(body, 'UTF-8');
        message.Body = payload;
      end
      message.Header = fields;
      options = matlab.net.http.HTTPOptions('ConnectTimeout', obj.Timeout, 'ResponseTimeout', obj.Timeout, ...
                                            'ConvertResponse', false, 'SavePayload', true);
      try
        response = message.send(matlab.net.URI(url), options);
      catch failure
        error('DseClient:connection', '%s %s failed: %s', method, url, failure.message);
      end
      status = double(response.StatusCode);
      bytes = uint8([]);
      if ~isempty(response.Body)
        bytes = response.Body.Payload;
        if isempty(bytes) && isa(response.Body.Data, 'uint8')
          bytes = response.Body.Data;
        end
      end
      bytes = uint8(bytes(:)');
    end

    function refused(obj, method, path, status, bytes)
      body = DseClient.utf8(bytes);
      problem = struct();
      try
        problem = jsondecode(body);
      catch
      end
      if ~isstruct(problem) || ~isfield(problem, 'detail')
        obj.LastError = struct('status', status, 'body', body);
        shown = body(1:min(end, 300));
        error(sprintf('DseClient:http%d', status), 'DSE service: %s %s answered %d: %s', method, path, status, shown);
      end
      obj.LastError = problem;
      title = '';
      if isfield(problem, 'title')
        title = [char(problem.title) ': '];
      end
      message = sprintf('DSE service (%d): %s%s', status, title, char(problem.detail));
      errors = {};
      if isfield(problem, 'errors')
        errors = problem.errors;
        if isstruct(errors)
          errors = num2cell(errors);
        end
      end
      for k = 1:numel(errors)
        field = char(errors{k}.field);
        said = char(errors{k}.message);
        if strncmp(said, field, numel(field))
          message = sprintf('%s\n  %s', message, said);
        else
          message = sprintf('%s\n  %s: %s', message, field, said);
        end
      end
      error(sprintf('DseClient:http%d', status), '%s', message);
    end
  end

  methods (Static)
    function text = encode(problem)
      % text = DseClient.encode(problem)  The problem document as JSON text, every matrix as a list of rows.
      doc = problem;
      if isfield(doc, 'system')
        system = doc.system;
        system.A = DseClient.rows(system.A);
        if isfield(system, 'B')
          if isempty(system.B)
            system = rmfield(system, 'B');
          else
            system.B = DseClient.rows(system.B);
          end
        end
        doc.system = system;
      end
      if isfield(doc, 'nodes')
        nodes = DseClient.as_cell(doc.nodes);
        for k = 1:numel(nodes)
          if isfield(nodes{k}, 'C')
            nodes{k}.C = DseClient.rows(nodes{k}.C);
          end
        end
        doc.nodes = nodes;
      end
      if isfield(doc, 'edges')
        doc.edges = DseClient.as_cell(doc.edges);
      end
      if isfield(doc, 'adjacency')
        doc.adjacency = DseClient.rows(doc.adjacency);
      end
      if isfield(doc, 'options')
        doc.options = DseClient.plain(doc.options);
      end
      text = jsonencode(doc);
    end

    function r = rows(M)
      % r = DseClient.rows(M)  M as a cell array of rows, each a cell array of numbers: jsonencode then writes
      % [[...], ...] for every shape (a scalar as [[a]], a 1×n row as [[...]]); an empty M (0 rows) as [].
      % A matrix already given as such a cell array (or as nested cells) is returned unchanged.
      if iscell(M)
        r = M;
        return;
      end
      if ~(isnumeric(M) || islogical(M)) || ndims(M) > 2
        error('DseClient:usage', 'a matrix must be a numeric 2-D array, not a %s', class(M));
      end
      r = cell(1, size(M, 1));
      for i = 1:size(M, 1)
        r{i} = num2cell(double(M(i, :)));
      end
    end
  end

  methods (Static, Access = private)
    function value = plain(value)
      % Options and other values: a struct field by field, a matrix (not a scalar) as rows.
      if isstruct(value) && isscalar(value)
        names = fieldnames(value);
        for k = 1:numel(names)
          value.(names{k}) = DseClient.plain(value.(names{k}));
        end
      elseif (isnumeric(value) || islogical(value)) && ~isscalar(value) && ~isempty(value)
        value = DseClient.rows(value);
      end
    end

    function items = as_cell(items)
      % A struct array, a cell array or an empty value as a 1×k cell array (encoded as a JSON array).
      if isempty(items)
        items = {};
      elseif isstruct(items)
        items = num2cell(items(:)');
      elseif ~iscell(items)
        error('DseClient:usage', 'nodes and edges must be struct arrays or cell arrays of structs');
      else
        items = items(:)';
      end
    end

    function line = progress_line(d)
      line = sprintf('design %d: %s', d.id, d.status);
      if isfield(d, 'outcome') && ~isempty(d.outcome)
        line = sprintf('%s, outcome %s', line, d.outcome);
      end
      if isfield(d, 'progress') && isstruct(d.progress) && isfield(d.progress, 'index')
        p = d.progress;
        line = sprintf('%s, iteration %d', line, p.index);
        if isfield(p, 'spectral_radius') && isnumeric(p.spectral_radius) && ~isempty(p.spectral_radius)
          line = sprintf('%s, rho(S) = %.6g', line, p.spectral_radius);
        end
        if isfield(p, 'complementarity_gap') && isnumeric(p.complementarity_gap) && ~isempty(p.complementarity_gap)
          line = sprintf('%s, ||QP - I|| = %.3g', line, p.complementarity_gap);
        end
      end
      if isfield(d, 'error') && ~isempty(d.error)
        line = sprintf('%s: %s', line, d.error);
      end
    end

    function opts = options(args, defaults)
      % Name-value pairs over defaults; names compared without case.
      opts = defaults;
      names = fieldnames(defaults);
      if mod(numel(args), 2) ~= 0
        error('DseClient:usage', 'options come as name-value pairs');
      end
      for k = 1:2:numel(args)
        match = find(strcmpi(char(args{k}), names));
        if isempty(match)
          error('DseClient:usage', 'unknown option ''%s''; known: %s', char(args{k}), strjoin(names', ', '));
        end
        opts.(names{match}) = args{k + 1};
      end
    end

    function yes = has_matlab_http()
      yes = false;
      if exist('OCTAVE_VERSION', 'builtin')
        return;
      end
      try
        yes = usejava('jvm') && exist('matlab.net.http.RequestMessage', 'class') == 8;
      catch
        yes = false;
      end
    end

    function yes = is_text(value)
      yes = ischar(value) || (isa(value, 'string') && isscalar(value));
    end

    function quoted = shell_quote(arg)
      if ispc()
        quoted = ['"' strrep(arg, '"', '\"') '"'];
      else
        quoted = ['''' strrep(arg, '''', '''\''''') ''''];
      end
    end

    function text = utf8(bytes)
      if isempty(bytes)
        text = '';
      else
        text = native2unicode(uint8(bytes(:)'), 'UTF-8');
      end
    end

    function text = read_text(path)
      text = DseClient.utf8(DseClient.read_bytes(path));
    end

    function bytes = read_bytes(path)
      fid = fopen(path, 'r');
      if fid < 0
        bytes = uint8([]);
        return;
      end
      bytes = fread(fid, Inf, '*uint8')';
      fclose(fid);
    end

    function write_bytes(path, bytes)
      fid = fopen(path, 'w');
      if fid < 0
        error('DseClient:io', 'cannot write %s', path);
      end
      fwrite(fid, bytes, 'uint8');
      fclose(fid);
    end

    function remove(path)
      if exist(path, 'file') == 2
        delete(path);
      end
    end
  end
end
